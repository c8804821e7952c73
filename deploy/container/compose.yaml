# Router, stub, GCS and a watcher. The GCS shares the stub's network namespace, so it
# reaches the vehicles on 127.0.0.1:14540.. exactly as on one laptop; everything else
# meets through the zenoh router.
services:
  router:
    image: antijam
    build: { context: ../.., dockerfile: deploy/container/Dockerfile }
    command: ["router", "--config", "/etc/antijam/router.json5"]
    volumes: ["./etc:/etc/antijam:ro"]
    restart: on-failure
  sitl:
    image: antijam
    command: ["sitl", "--scenario", "/etc/antijam/scenario.toml", "--base-port", "14540"]
    volumes: ["./etc:/etc/antijam:ro"]
    restart: on-failure
  gcs:
    image: antijam
    command: ["gcs", "--config", "/etc/antijam/gcs.toml"]
    network_mode: "service:sitl"
    depends_on: [router, sitl]
    volumes: ["./etc:/etc/antijam:ro"]
    restart: on-failure
  watch:
    image: antijam
    command: ["watch", "--config", "/etc/antijam/watch-client.json5"]
    depends_on: [router]
    volumes: ["./etc:/etc/antijam:ro"]
    tty: true
