# docker-compose.yml — a stage on one host: three stateless blushd replicas
# sharing one subjects volume, behind HAProxy (deploy/haproxy/haproxy.cfg),
# and one NATS server with JetStream (service nats) that carries the stage
# across the replicas (blushd --bus, BLUSHD_BUS below; docs/DEPLOY.md).
#
#   docker compose -f deploy/docker-compose.yml up -d --build
#   docker compose -f deploy/docker-compose.yml run --rm seed     # a demo subject
#   blush-client --connect 127.0.0.1:7421 --token-file deploy/secrets/operator.token subjects
#
# Both images build from deploy/Dockerfile (targets runtime and haproxy),
# whose build stage runs the README's scripts/install-deps.sh.
# NOTE: not started on the machine where it was written (no Docker engine
# there); `docker compose config` validates it. docs/DEPLOY.md has the rest.
#
# Before the first `up`:
#   mkdir -p deploy/secrets
#   printf 'operator %s stage-operator\nviewer %s stage-viewers\n' \
#     "$(openssl rand -hex 16 | tee deploy/secrets/operator.token)" \
#     "$(openssl rand -hex 16 | tee deploy/secrets/viewer.token)" > deploy/secrets/tokens
#   openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj /CN=blush.example \
#     -keyout /tmp/k.pem -out /tmp/c.pem && cat /tmp/c.pem /tmp/k.pem > deploy/secrets/tls.pem
#   (a real certificate in production; the PEM holds certificate and key)

name: blush

x-blushd: &blushd
  build:
    context: ..
    dockerfile: deploy/Dockerfile
    target: runtime
  image: blush/blushd:latest
  restart: unless-stopped
  # Limits and addresses: the same variables systemd reads from blushd.conf.
  env_file: blushd.conf.example
  environment:
    BLUSHD_TOKENS: /run/secrets/blush_tokens
    # One stage across the three replicas; empty for none.
    BLUSHD_BUS: nats://nats:4222
  depends_on: [nats]
  secrets:
    - blush_tokens
  volumes:
    - subjects:/var/lib/blush/subjects
  # Clean shutdown on SIGTERM: clients reconnect through HAProxy to the
  # other replicas and their client library restores rigs and states.
  stop_signal: SIGTERM
  stop_grace_period: 15s
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  tmpfs: [/tmp]
  expose: ["7421", "9100"]
  healthcheck:
    test: ["CMD", "/usr/local/bin/blushd-healthcheck"]
    interval: 5s
    timeout: 3s
    retries: 3
    start_period: 10s
  deploy:
    resources:
      limits: {cpus: "2", memory: 2g}
      reservations: {cpus: "0.5", memory: 256m}

services:
  # NATS with JetStream: the stage's key-value buckets (the latest state of
  # every shared instance, the replicas' presence) in the nats-data volume,
  # so a restart of this service loses nothing the replicas had put.
  nats:
    image: nats:2.9.10
    restart: unless-stopped
    command: ["-js", "-sd", "/data", "-m", "8222"]
    volumes:
      - nats-data:/data
    expose: ["4222", "8222"]
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    stop_signal: SIGTERM
  blushd1:
    <<: *blushd
    hostname: blushd1
  blushd2:
    <<: *blushd
    hostname: blushd2
  blushd3:
    <<: *blushd
    hostname: blushd3

  haproxy:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      target: haproxy
    image: blush/haproxy:latest
    restart: unless-stopped
    depends_on: [blushd1, blushd2, blushd3]
    environment:
      BLUSH_TCP_BIND: ":7421"
      BLUSH_TLS_BIND: ":7443"
      BLUSH_TLS_CERT: /run/secrets/blush_tls
      BLUSH_STATS_BIND: ":8404"
      # The replicas share their stages over the bus (BLUSHD_BUS above), so
      # clients go to the least busy one instead of by source address.
      BLUSH_BALANCE: leastconn
      BLUSHD1_ADDR: blushd1:7421
      BLUSHD2_ADDR: blushd2:7421
      BLUSHD3_ADDR: blushd3:7421
    secrets:
      - source: blush_tls
        mode: 0440
    ports:
      # TLS for everyone; plain TCP and stats only on this host's loopback.
      - "7443:7443"
      - "127.0.0.1:7421:7421"
      - "127.0.0.1:8404:8404"
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    stop_signal: SIGUSR1
    stop_grace_period: 15s

  # One-shot: writes a synthetic demo subject into the shared volume, then
  # asks the replicas to reload (blushd reloads its folder on SIGHUP).
  #   docker compose -f deploy/docker-compose.yml run --rm seed
  #   docker compose -f deploy/docker-compose.yml kill -s HUP blushd1 blushd2 blushd3
  seed:
    image: blush/blushd:latest
    profiles: [tools]
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        set -e; test -e /var/lib/blush/subjects/demo.exr && exit 0;
        blush synth --out /tmp/synth --size 512 --seed 1;
        cp /tmp/synth/subject.exr /var/lib/blush/subjects/.demo.exr.tmp;
        mv /var/lib/blush/subjects/.demo.exr.tmp /var/lib/blush/subjects/demo.exr
    volumes:
      - subjects:/var/lib/blush/subjects
    tmpfs: [/tmp]

  # A load-test client on the same network (docs/DEPLOY.md: farm).
  #   docker compose -f deploy/docker-compose.yml run --rm loadtest
  loadtest:
    image: blush/blushd:latest
    profiles: [tools]
    depends_on: [haproxy]
    secrets: [blush_operator_token]
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        exec blush-client --connect haproxy:7421 --token "$$(cat /run/secrets/blush_operator_token)"
        loadtest demo/stage --viewers 32 --fps 30 --rate 30 --duration 20

volumes:
  # One volume for every replica. On one host a named volume; for replicas
  # on several hosts use a network filesystem (NFS, CephFS) that keeps
  # rename() atomic within a folder (docs/DEPLOY.md).
  subjects: {}
  # JetStream's store (docs/DEPLOY.md).
  nats-data: {}

secrets:
  blush_tokens:
    file: ./secrets/tokens
  blush_operator_token:
    file: ./secrets/operator.token
  blush_tls:
    file: ./secrets/tls.pem
