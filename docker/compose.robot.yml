# The robot profile: the plant is the UDP gateway to a real robot (or `biped robot-emulator`) instead of
# the simulator; the controllers are untouched.
#   docker compose -f docker/docker-compose.yml -f docker/compose.robot.yml up -d
# The robot's firmware speaks docs/robot-protocol.md to UDP port BIPED_GATEWAY_PORT (7600) of this host
# (`biped robot-emulator --gateway 127.0.0.1:7600` on the host rehearses it); BIPED_GATEWAY_ROBOT
# (host:port) pins the robot's address, else the first sender's is pinned. The watchdogs' settings pass
# through (plant/README.md).
version: "3.8"
services:
  plant:
    environment:
      BIPED_PLANT: gateway
      BIPED_GATEWAY_LISTEN: 0.0.0.0:7600
      BIPED_GATEWAY_ROBOT: ${BIPED_GATEWAY_ROBOT:-}
      BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS: ${BIPED_GATEWAY_COMMAND_TIMEOUT_TICKS:-3}
      BIPED_GATEWAY_LINK_TIMEOUT_S: ${BIPED_GATEWAY_LINK_TIMEOUT_S:-0.05}
      BIPED_GATEWAY_MAX_JOINT_STEP: ${BIPED_GATEWAY_MAX_JOINT_STEP:-0.3}
    ports: ["${BIPED_GATEWAY_PORT:-7600}:7600/udp"]
