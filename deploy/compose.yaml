# docker-compose run of the same per-host commands a multi-machine deployment uses: `trustpatrol router`,
# `trustpatrol authority` and eight `trustpatrol robot`s, all meeting on the router over mutual TLS with the
# security files of `trustpatrol secure init` (README, "Run on several machines"). Each robot is given only its id, the router and its certificates: it joins the authority's
# run over Zenoh and gets the run id, the scenario and its route from it (start order does not matter).
#
#   docker build -f deploy/Dockerfile -t trustpatrol .
#   docker compose -f deploy/compose.yaml up --abort-on-container-exit
#   trustpatrol merge results/          # joins the per-process files into summary.json
#
# The `certs` service makes ./certs (the CA, one certificate per process, the router's router.json5) on
# the first `up`, with the router's certificate naming the host `router`, and keeps it afterwards: files
# already there (say, from `trustpatrol secure init certs --robots r1..r8 --router-host router`) are used
# as they are. Each container mounts only its own certificate folder, read-only. Every process writes its
# part of the results into the shared ./results volume. The run id ("compose") namespaces every key and the
# deployment's name ("compose") the join, so another run on the same router does not interfere.
version: "3.8"  # ignored by Compose v2; lets Compose v1 (docker-compose) validate it too

x-robot: &robot
  image: trustpatrol
  depends_on: [router]  # not on the authority: a robot waits for it by itself

services:
  certs:
    image: trustpatrol
    entrypoint: ["sh", "-c"]
    command: ["test -f /certs/ca.pem || trustpatrol secure init /certs --robots r1..r8 --router-host router"]
    volumes: ["../certs:/certs"]

  router:
    # the embedded router on the file zenohd reads: `image: eclipse/zenoh:1.10.2` with
    # `command: ["-c", "/certs/router/router.json5"]` runs the same configuration (README, step 3)
    image: trustpatrol
    depends_on:
      certs:
        condition: service_completed_successfully
    command: ["router", "--config", "/certs/router/router.json5"]  # listens on tls/0.0.0.0:7447, TLS links only
    ports: ["7447:7447"]
    volumes: ["../certs/router:/certs/router:ro"]

  authority:
    image: trustpatrol
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    depends_on: [router]
    command: ["authority", "--router", "tls/router:7447", "--tls", "/certs/authority", "--deployment", "compose",
              "--run-id", "compose", "--scenario", "/app/common/model/scenarios/museum.toml", "--out", "/results",
              "--start-timeout", "120"]
    volumes: ["../results:/results", "../certs/authority:/certs/authority:ro"]

  r1:
    <<: *robot
    command: ["robot", "--id", "r1", "--router", "tls/router:7447", "--tls", "/certs/r1", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r1:/certs/r1:ro"]

  r2:
    <<: *robot
    command: ["robot", "--id", "r2", "--router", "tls/router:7447", "--tls", "/certs/r2", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r2:/certs/r2:ro"]

  r3:
    <<: *robot
    command: ["robot", "--id", "r3", "--router", "tls/router:7447", "--tls", "/certs/r3", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r3:/certs/r3:ro"]

  r4:
    <<: *robot
    command: ["robot", "--id", "r4", "--router", "tls/router:7447", "--tls", "/certs/r4", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r4:/certs/r4:ro"]

  r5:
    <<: *robot
    command: ["robot", "--id", "r5", "--router", "tls/router:7447", "--tls", "/certs/r5", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r5:/certs/r5:ro"]

  r6:
    <<: *robot
    command: ["robot", "--id", "r6", "--router", "tls/router:7447", "--tls", "/certs/r6", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r6:/certs/r6:ro"]

  r7:
    <<: *robot
    command: ["robot", "--id", "r7", "--router", "tls/router:7447", "--tls", "/certs/r7", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r7:/certs/r7:ro"]

  r8:
    <<: *robot
    command: ["robot", "--id", "r8", "--router", "tls/router:7447", "--tls", "/certs/r8", "--deployment", "compose",
              "--out", "/results"]
    volumes: ["../results:/results", "../certs/r8:/certs/r8:ro"]
