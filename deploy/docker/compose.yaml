# lanebus on one Docker host: a Zenoh router, the coordinator (learner), a recorder and N actors.
#   docker compose -f deploy/docker/compose.yaml up --build --scale actor=4
# The run's name is LANEBUS_RUN (default "compose"); the learner accepts actor ids 0..LANEBUS_ACTOR_IDS-1, and
# every actor is handed a free one by the coordinator, so `--scale actor=N` needs nothing else. The run folder
# and the archive (runs/<run>/archive.mcap) land on the named volume `runs`. The router admits anyone on the
# compose network (plain config); docs/deploying.md says how to switch to user/password and access control.
x-lanebus: &lanebus
  image: lanebus:latest
  build:
    context: ../..
    dockerfile: deploy/docker/Dockerfile
  restart: "no"

services:
  router:
    <<: *lanebus
    command: ["router", "--bus.listen", "tcp/0.0.0.0:7447"]
    ports:
      - "7447:7447"   # for actors started by hand on other hosts; the router is never scaled

  learner:
    <<: *lanebus
    command: ["train", "--bus.connect", "tcp/router:7447", "--run", "${LANEBUS_RUN:-compose}",
              "--roles", "learner", "--actor-ids", "${LANEBUS_ACTOR_IDS:-64}",
              "--steps", "${LANEBUS_STEPS:-8000}", "--out", "/runs", "--quiet"]
    volumes:
      - runs:/runs
    depends_on:
      - router

  recorder:
    <<: *lanebus
    command: ["record", "--bus.connect", "tcp/router:7447", "--run", "${LANEBUS_RUN:-compose}",
              "--archive", "/runs/${LANEBUS_RUN:-compose}/archive.mcap"]
    volumes:
      - runs:/runs
    depends_on:
      - router

  actor:
    <<: *lanebus
    command: ["actor", "--bus.connect", "tcp/router:7447", "--run", "${LANEBUS_RUN:-compose}"]
    depends_on:
      - learner

volumes:
  runs: {}
