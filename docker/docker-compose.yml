# The stack of one robot around the eclipse/zenoh router.
#   docker compose -f docker/docker-compose.yml up --build
# then, from the host:  BIPED_ZENOH_CONNECT=tcp/127.0.0.1:7447 biped status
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
    volumes: ["./router.json5:/etc/zenoh/router.json5:ro"]
    ports: ["7447:7447"]
  plant:
    <<: *service
    command: ["service", "plant"]
  estimation:
    <<: *service
    command: ["service", "estimation"]
  analytic:
    <<: *service
    command: ["service", "analytic"]
  learning:
    <<: *service
    command: ["service", "learning"]
    volumes: ["learning-models:/opt/biped/runs"]
  motion:
    <<: *service
    command: ["service", "motion"]

volumes:
  learning-models:
