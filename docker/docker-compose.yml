# One robot's stack: the eclipse/zenoh router and the five biped services, authenticated with a
# per-role ACL. Works with docker-compose v1 and `docker compose` v2.
#   biped secrets --out docker/secrets        # once: the router's dictionary + one env file per service
#   docker compose -f docker/docker-compose.yml up -d --build
#   docker compose -f docker/docker-compose.yml ps      # every service healthy within ~1 min
# Then, from the host (as the orchestrator's user):
#   export BIPED_ZENOH_CONNECT=tcp/127.0.0.1:7447 BIPED_ZENOH_CREDENTIALS=docker/secrets/credentials.txt
#   biped status; biped push 2.0; biped reset; biped walk --mode learned --step-size 0.03
# The real robot instead of the simulator: add `-f docker/compose.robot.yml` (the UDP gateway).
# Environment (host shell or docker/.env): BIPED_ROBOT (r0), BIPED_MODE (analytic), BIPED_STEP_SIZE (0),
# BIPED_TIMING (realtime), BIPED_PARAMS (parameter tree JSON, `biped params --json`), BIPED_ZENOH_PORT (7447).
version: "3.8"

x-service: &service
  image: ${BIPED_IMAGE:-biped:latest}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  init: true
  environment:
    BIPED_ZENOH_CONNECT: tcp/router:7447
    BIPED_ROBOT: ${BIPED_ROBOT:-r0}
    BIPED_TIMING: ${BIPED_TIMING:-realtime}
    BIPED_MODE: ${BIPED_MODE:-analytic}
    BIPED_STEP_SIZE: ${BIPED_STEP_SIZE:-0}
    BIPED_PARAMS: ${BIPED_PARAMS:-}
  depends_on: [router]
  restart: unless-stopped

x-healthcheck: &healthcheck
  interval: 10s
  timeout: 8s
  retries: 3
  start_period: 60s

services:
  router:
    # zenohd of the eclipse-zenoh release that pyproject.toml pins (tests/test_docker.py checks it)
    image: eclipse/zenoh:1.10.2
    init: true
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes: ["./router.json5:/etc/zenoh/router.json5:ro",
              "./secrets/credentials.txt:/etc/zenoh/secrets/credentials.txt:ro"]
    ports: ["${BIPED_ZENOH_PORT:-7447}:7447"]
    restart: unless-stopped
  plant:
    <<: *service
    command: ["service", "plant"]
    env_file: [secrets/plant.env]  # BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD of its role
    healthcheck: {<<: *healthcheck, test: ["CMD", "nice", "-n", "19", "python", "-m", "services.runtime.health", "plant", "--timeout", "5"]}
  estimation:
    <<: *service
    command: ["service", "estimation"]
    env_file: [secrets/estimation.env]
    healthcheck: {<<: *healthcheck, test: ["CMD", "nice", "-n", "19", "python", "-m", "services.runtime.health", "estimation", "--timeout", "5"]}
  analytic:
    <<: *service
    command: ["service", "analytic"]
    env_file: [secrets/analytic.env]
    healthcheck: {<<: *healthcheck, test: ["CMD", "nice", "-n", "19", "python", "-m", "services.runtime.health", "analytic", "--timeout", "5"]}
  learning:
    <<: *service
    command: ["service", "learning"]
    env_file: [secrets/learning.env]
    volumes: ["learned-models:/opt/biped/models"]  # the learner's saved versions survive restarts
    healthcheck: {<<: *healthcheck, test: ["CMD", "nice", "-n", "19", "python", "-m", "services.runtime.health", "learning", "--timeout", "5"]}
  motion:
    <<: *service
    command: ["service", "motion"]
    env_file: [secrets/motion.env]
    healthcheck: {<<: *healthcheck, test: ["CMD", "nice", "-n", "19", "python", "-m", "services.runtime.health", "motion", "--timeout", "5"]}
  campaign:
    # on demand, as the orchestrator, results in the `results` volume:
    #   docker compose -f docker/docker-compose.yml run --rm campaign \
    #     run campaigns/quick.toml --attach r0 --out results/quick
    <<: *service
    profiles: ["campaign"]
    restart: "no"
    entrypoint: ["biped", "campaign"]
    command: ["--help"]
    env_file: [secrets/orchestrator.env]
    volumes: ["results:/opt/biped/results"]

volumes:
  learned-models:
  results:
