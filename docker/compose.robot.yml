# The robot profile: the plant is the UDP gateway to a real robot (or `biped robot-emulator`) instead of
# the simulator; the controllers are untouched.
#   docker compose -f docker/docker-compose.yml -f docker/compose.robot.yml up -d
# The robot's firmware sends its SensorFrames to UDP port BIPED_GATEWAY_PORT (7600) of this host;
# BIPED_GATEWAY_ROBOT (host:port) pins the robot's address, else the first sender's is used.
version: "3.8"
services:
  plant:
    environment:
      BIPED_PLANT: gateway
      BIPED_GATEWAY_LISTEN: 0.0.0.0:7600
      BIPED_GATEWAY_ROBOT: ${BIPED_GATEWAY_ROBOT:-}
    ports: ["${BIPED_GATEWAY_PORT:-7600}:7600/udp"]
