# The meshslam mission as containers: 2 standing relays, 3 robot agents (robot 3 carries a
# relay), the console, and the simulator that drives the agents over the sensor bus. See deploy/README.md.
#
#   bash deploy/build-images.sh                  # local images, no registry
#   docker-compose -f deploy/docker-compose.yml up -d
#   open http://127.0.0.1:8080/                  # the console (MESHSLAM_CONSOLE_PORT)
#   docker-compose -f deploy/docker-compose.yml down -v
#
# Compose file format: the Compose Specification (no `version:` key), read by
# docker-compose 1.27+ and `docker compose` v2 (`depends_on: condition` needs it).
#
# Networks: `mesh` carries every Zenoh link and is the one that gets impaired (from the
# host, inside each container's network namespace: per pair from the simulator's radio
# model by `meshslam-sim impair-follow`, or by hand with deploy/impair.sh);
# `sensors` is the simulator's sensor bus to the agents and is never impaired. No
# container needs NET_ADMIN: nothing inside a container changes its own links.
#
# Images are built locally (`pull_policy: never`: there is no registry to pull from).

x-node: &node
  restart: "no"
  pull_policy: never
  read_only: true
  security_opt: ["no-new-privileges:true"]
  cap_drop: [ALL]
  tmpfs: [/tmp]
  environment:
    RUST_LOG: ${MESHSLAM_LOG:-info,zenoh=warn}
  stop_grace_period: 5s

services:
  relay-1:
    <<: *node
    image: meshslam-relay:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/relay.toml"]
    volumes:
      - ./config/relay-1.toml:/etc/meshslam/relay.toml:ro
    networks: [mesh]
    healthcheck: &mesh-health
      test: ["CMD", "/usr/local/bin/meshslam-health", "tcp", "127.0.0.1:7447"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 1s

  relay-2:
    <<: *node
    image: meshslam-relay:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/relay.toml"]
    volumes:
      - ./config/relay-2.toml:/etc/meshslam/relay.toml:ro
    networks: [mesh]
    healthcheck: *mesh-health
    depends_on:
      relay-1: {condition: service_healthy}

  agent-1:
    <<: *node
    image: meshslam-agent:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/agent.toml"]
    volumes:
      - ./config/agent-1.toml:/etc/meshslam/agent.toml:ro
      - agent-1-store:/var/lib/meshslam
    networks: [mesh, sensors]
    healthcheck: &agent-health
      test: ["CMD", "/usr/local/bin/meshslam-health", "tcp", "127.0.0.1:7448"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 1s
    depends_on: &agent-deps
      relay-1: {condition: service_healthy}
      relay-2: {condition: service_healthy}
      sim: {condition: service_healthy}

  agent-2:
    <<: *node
    image: meshslam-agent:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/agent.toml"]
    volumes:
      - ./config/agent-2.toml:/etc/meshslam/agent.toml:ro
      - agent-2-store:/var/lib/meshslam
    networks: [mesh, sensors]
    healthcheck: *agent-health
    depends_on: *agent-deps

  agent-3:
    <<: *node
    image: meshslam-agent:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/agent.toml"]
    volumes:
      - ./config/agent-3.toml:/etc/meshslam/agent.toml:ro
      - agent-3-store:/var/lib/meshslam
    networks: [mesh, sensors]
    # Carries a relay: a router listening on 7447 like the standing relays.
    healthcheck: *mesh-health
    depends_on: *agent-deps

  console:
    <<: *node
    image: meshslam-console:${MESHSLAM_TAG:-dev}
    command: ["--config", "/etc/meshslam/console.toml"]
    volumes:
      - ./config/console.toml:/etc/meshslam/console.toml:ro
    networks: [mesh]
    ports:
      - "${MESHSLAM_CONSOLE_BIND:-127.0.0.1}:${MESHSLAM_CONSOLE_PORT:-8080}:8080"
    healthcheck:
      test: ["CMD", "/usr/local/bin/meshslam-health", "http", "127.0.0.1:8080", "/api/session"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 1s
    depends_on:
      relay-1: {condition: service_healthy}
      relay-2: {condition: service_healthy}

  # The simulator, on the sensor bus only: the site, the robots' bodies and sensors and the
  # radio model, in real time; every agent dials it (`[drive] kind = "bus"`) and the
  # mission starts when all three have answered. It reports each robot's radio links in
  # its sensor frames (the console's topology), and writes the radio model's link table
  # for every pair of mesh nodes (the two standing relays at the site's docks, the
  # console at home) to links.json in the `sim-run` volume. The host applies that table
  # to the containers' mesh interfaces, per pair, with
  # `sudo meshslam-sim impair-follow -p <project>` (deploy/README.md): the simulator
  # itself has no NET_ADMIN and touches no namespace.
  sim:
    <<: *node
    image: meshslam-sim:${MESHSLAM_TAG:-dev}
    command: ["mission", "--realtime", "--external-agents", "--bus-listen", "tcp/0.0.0.0:7500",
              "--bus-ready-timeout-s", "120", "--mission", "sar", "--robots", "3", "--world", "${MESHSLAM_SIM_WORLD:-office}",
              "--standing-relays", "2", "--carry-relays", "0", "--links-out", "/var/lib/meshslam/links.json",
              "--duration", "${MESHSLAM_SIM_DURATION_S:-3600}", "--quiet"]
    volumes:
      - sim-run:/var/lib/meshslam
    networks: [sensors]
    healthcheck:
      test: ["CMD", "/usr/local/bin/meshslam-health", "tcp", "127.0.0.1:7500"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 1s

networks:
  mesh:
    driver: bridge
  sensors:
    driver: bridge
    # The sensor bus reaches nothing outside the mission.
    internal: true

volumes:
  agent-1-store:
  agent-2-store:
  agent-3-store:
  # The simulator's link feed (links.json), read by `meshslam-sim impair-follow` on the host.
  sim-run:
