# docker-compose run of the same per-host commands a multi-machine deployment uses: a Zenoh router (the
# official eclipse/zenoh image), `trustpatrol authority` and eight `trustpatrol robot`s, all meeting on the
# router. Each robot is given only its id and the router: it joins the authority's run over Zenoh and gets
# the run id, the scenario and its route from it (start order does not matter).
#
#   docker build -f deploy/Dockerfile -t trustpatrol .
#   docker compose -f deploy/compose.yaml up --abort-on-container-exit
#   trustpatrol merge results/          # joins the per-process files into summary.json
#
# Every process writes its part of the results into the shared ./results volume. The run id ("compose")
# namespaces every key and the deployment name ("compose") the join, so another run on the same router
# does not interfere.
version: "3.8"  # ignored by Compose v2; lets Compose v1 (docker-compose) validate it too

x-robot: &robot
  image: trustpatrol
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
    command: ["authority", "--router", "tcp/router:7447", "--deployment", "compose", "--run-id", "compose",
              "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results",
              "--start-timeout", "120"]
    volumes: ["../results:/results"]

  r1:
    <<: *robot
    command: ["robot", "--id", "r1", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r2:
    <<: *robot
    command: ["robot", "--id", "r2", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r3:
    <<: *robot
    command: ["robot", "--id", "r3", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r4:
    <<: *robot
    command: ["robot", "--id", "r4", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r5:
    <<: *robot
    command: ["robot", "--id", "r5", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r6:
    <<: *robot
    command: ["robot", "--id", "r6", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r7:
    <<: *robot
    command: ["robot", "--id", "r7", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]

  r8:
    <<: *robot
    command: ["robot", "--id", "r8", "--router", "tcp/router:7447", "--deployment", "compose",
              "--out", "/results"]
