# The stack of one robot around the eclipse/zenoh router, authenticated with a per-role ACL.
#   biped secrets --out docker/secrets      # once per stack: the router's dictionary + one env file per service
#   docker compose -f docker/docker-compose.yml up --build
# then, from the host (as the orchestrator's user):
#   BIPED_ZENOH_CONNECT=tcp/127.0.0.1:7447 BIPED_ZENOH_CREDENTIALS=docker/secrets/credentials.txt biped status
x-service: &service
  build: { context: .., dockerfile: docker/Dockerfile }
  environment:
    BIPED_ZENOH_CONNECT: tcp/router:7447
    BIPED_ROBOT: ${BIPED_ROBOT:-r0}
    BIPED_TIMING: ${BIPED_TIMING:-lockstep}
    BIPED_PARAMS: ${BIPED_PARAMS:-}  # the parameter tree as JSON (empty: defaults; `biped params --json`)
  depends_on: [router]
  restart: on-failure

services:
  router:
    # zenohd; pin the tag to the eclipse-zenoh release of pyproject.toml for a reproducible stack
    image: eclipse/zenoh:latest
    init: true
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes: ["./router.json5:/etc/zenoh/router.json5:ro",
              "./secrets/credentials.txt:/etc/zenoh/secrets/credentials.txt:ro"]
    ports: ["7447:7447"]
  plant:
    <<: *service
    command: ["service", "plant"]
    env_file: [secrets/plant.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role
  estimation:
    <<: *service
    command: ["service", "estimation"]
    env_file: [secrets/estimation.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role
  analytic:
    <<: *service
    command: ["service", "analytic"]
    env_file: [secrets/analytic.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role
  learning:
    <<: *service
    command: ["service", "learning"]
    env_file: [secrets/learning.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role
    volumes: ["learning-models:/opt/biped/runs"]
  motion:
    <<: *service
    command: ["service", "motion"]
    env_file: [secrets/motion.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role

volumes:
  learning-models:
