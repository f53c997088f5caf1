# Where the eclipse/zenoh image cannot be pulled (machines without a registry, the Docker tests): the
# router is the project image running `biped router`, the same Zenoh core with the same ACL.
#   docker compose -f docker/docker-compose.yml -f docker/compose.local-router.yml up -d
version: "3.8"
services:
  router:
    image: ${BIPED_IMAGE:-biped:latest}
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--credentials", "/etc/zenoh/secrets/credentials.txt"]
    environment:
      BIPED_ZENOH_CONNECT: tcp/0.0.0.0:7447
