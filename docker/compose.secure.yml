# The deformo team of compose.yml in secure mode (README, "Security"): every link mutual TLS
# with the team's CA, each process's certificate mounted read-only, the team's access rules
# enforced by every receiver. Make the certificates first, for the mission's team and size:
#
#   mission certs --team hexagon --robots 6 --out docker/certs
#   docker/build.sh
#   docker compose -f docker/compose.secure.yml up -d      (or docker-compose)
#
# A robot's certificate is its identity, so the agents are six services (agent-0 … agent-5,
# each mounting only its own directory) instead of one scaled service with `--id auto`. For
# another team size, add or remove agent services and make certificates for that size.
#
# Settings: those of compose.yml, and
#   DEFORMO_CERTS   the directory `mission certs` wrote (./certs, next to this file)

x-agent: &agent
  image: ${DEFORMO_IMAGE:-deformo:latest}
  environment:
    RUST_LOG: ${DEFORMO_LOG:-info,zenoh=warn}
  networks:
    - physics
    - team
  depends_on:
    - world
  stop_grace_period: 5s

services:
  world:
    image: ${DEFORMO_IMAGE:-deformo:latest}
    environment:
      RUST_LOG: ${DEFORMO_LOG:-info,zenoh=warn}
    command:
      - sim-world
      - /missions/${DEFORMO_MISSION:-hexagon.toml}
      - --out
      - /records
      - --resume
      - /records
      - --full-duration
      - --status
      - --listen-subnet
      - ${DEFORMO_PHYSICS_SUBNET:-10.77.1.0/24}:7447
      - --no-multicast-scouting
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_MISSIONS:-../missions}:/missions:ro
      - ${DEFORMO_RECORDS:-../runs/compose}:/records
      - ${DEFORMO_CERTS:-./certs}/world:/tls:ro
    networks:
      - physics
    stop_grace_period: 5s

  agent-0:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "0"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-0:/tls:ro

  agent-1:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "1"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-1:/tls:ro

  agent-2:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "2"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-2:/tls:ro

  agent-3:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "3"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-3:/tls:ro

  agent-4:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "4"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-4:/tls:ro

  agent-5:
    <<: *agent
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - "5"
      - --connect
      - tls/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      - --lease-ms
      - "3000"
      - --tls
      - /tls
    volumes:
      - ${DEFORMO_CERTS:-./certs}/robot-5:/tls:ro

networks:
  physics:
    internal: true
    ipam:
      config:
        - subnet: ${DEFORMO_PHYSICS_SUBNET:-10.77.1.0/24}
  team:
    internal: true
    ipam:
      config:
        - subnet: ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}
