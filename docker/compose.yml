# A deformo team as containers on one host: one world, N agents.
#
#   docker/build.sh                                   # the image deformo:latest
#   docker compose -f docker/compose.yml up -d --scale agent=6
#   (or docker-compose; see README.md, "Containers")
#
# Two networks, as in the field: `physics` joins the world to every robot (sensing and
# actuation), `team` joins the robots to each other (position broadcasts). Both are internal
# (no route off the host, no gateway): a container cut off one of them has no other path to
# it, so a cut is a cut. Discovery does not use multicast: each agent connects to the world
# over `physics`, and Zenoh's gossip tells it the other agents' `team` addresses. Every
# process listens only on its address inside one subnet (--listen-subnet), so no agent is
# reachable over `physics` by another agent.
#
# Settings, from the environment or an .env file next to this one:
#   DEFORMO_IMAGE           the image (deformo:latest)
#   DEFORMO_MISSIONS        the directory mounted at /missions (../missions)
#   DEFORMO_MISSION         the mission file in it (hexagon.toml)
#   DEFORMO_TEAM            the mission's `name` (hexagon)
#   DEFORMO_RECORDS         the host directory of the world's records (../runs/compose)
#   DEFORMO_PHYSICS_SUBNET  the physics network (10.77.1.0/24)
#   DEFORMO_TEAM_SUBNET     the team network (10.77.2.0/24)
#   DEFORMO_LOG             the processes' log filter, RUST_LOG syntax (info,zenoh=warn)

services:
  world:
    image: ${DEFORMO_IMAGE:-deformo:latest}
    environment:
      RUST_LOG: ${DEFORMO_LOG:-info,zenoh=warn}
    # --resume on a records directory without a checkpoint starts the mission afresh; after a
    # restart of the container it continues from the last checkpoint, appending to the records.
    # A records directory holding a run of another mission file is refused (the world exits 2,
    # naming both): for a fresh start point DEFORMO_RECORDS at a new (or emptied) directory, or
    # add `--fresh` to this command (its records are then replaced).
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
    volumes:
      - ${DEFORMO_MISSIONS:-../missions}:/missions:ro
      - ${DEFORMO_RECORDS:-../runs/compose}:/records
    networks:
      - physics
    stop_grace_period: 5s

  agent:
    image: ${DEFORMO_IMAGE:-deformo:latest}
    environment:
      RUST_LOG: ${DEFORMO_LOG:-info,zenoh=warn}
    command:
      - agent
      - --team
      - ${DEFORMO_TEAM:-hexagon}
      - --id
      - auto
      - --connect
      - tcp/world:7447
      - --listen-subnet
      - ${DEFORMO_TEAM_SUBNET:-10.77.2.0/24}:7448
      - --no-multicast-scouting
      # A 3 s lease: a cut longer than that closes the team links, and the agents re-dial
      # their peers as soon as the network is back (from a new address too): README, "Healing".
      - --lease-ms
      - "3000"
    networks:
      - physics
      - team
    depends_on:
      - world
    stop_grace_period: 5s

  # Live retargeting from the host: a one-off container on `physics` (the world's network),
  # not started by `up`:
  #   docker compose -f docker/compose.yml run --rm operator \
  #     mission target --team hexagon -e tcp/world:7447 --no-multicast-scouting \
  #     --centroid 1,-1 --rotation-deg -30 --scale 1.2
  operator:
    image: ${DEFORMO_IMAGE:-deformo:latest}
    profiles:
      - tools
    networks:
      - physics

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
