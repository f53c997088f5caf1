"""What every part knows about the robot: its URDF and geometry (``robot``), the linear inverted
pendulum (``lipm``) and the pendulum-cart model (``pendulum_cart``). Pure: numpy only, no I/O
beyond reading the packaged URDF, no bus, no simulator."""
