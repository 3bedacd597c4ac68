# docker-compose run of the same processes the launcher starts: a Zenoh router (the official
# eclipse/zenoh image), the trust authority and eight robots, all meeting on the router.
#
#   docker build -f deploy/Dockerfile -t trustpatrol .
#   docker compose -f deploy/compose.yaml up --abort-on-container-exit
#   trustpatrol merge results/          # joins the per-process files into summary.json
#
# Every process writes its part of the results into the shared ./results volume. The run id
# ("compose") namespaces every key, so another run on the same router does not interfere.
version: "3.8"  # ignored by Compose v2; lets Compose v1 (docker-compose) validate it too

x-robot: &robot
  image: trustpatrol
  depends_on: [authority]
  volumes: ["../results:/results"]

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--cfg", "scouting/multicast/enabled:false", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]

  authority:
    image: trustpatrol
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    depends_on: [router]
    command: ["trustpatrol.authority", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results",
              "--start-timeout", "120"]
    volumes: ["../results:/results"]

  r1:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r1", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r2:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r2", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r3:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r3", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r4:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r4", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r5:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r5", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r6:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r6", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r7:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r7", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]

  r8:
    <<: *robot
    command: ["trustpatrol.agents", "--id", "r8", "--router", "tcp/router:7447", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results"]
