# A small farm on one host: NATS with JetStream, one editor-facing cadmeshd, two farm nodes.
#   podman compose -f deploy/compose.yaml up   (or docker compose)
# CAD files go in ./cad (read by all), outputs appear in ./cad-out.
services:
  nats:
    image: docker.io/library/nats:2.10
    command: ["-js", "-sd", "/data"]
    volumes:
      - nats-data:/data
    healthcheck:
      test: ["CMD", "wget", "-qO-", "http://127.0.0.1:8222/healthz"]

  cadmeshd:
    image: cadmesh:latest
    build:
      context: ..
      dockerfile: deploy/container/Containerfile
    environment:
      CADMESH_NATS: nats://nats:4222
      CADMESH_ALLOW_DIRS: /srv/cad:/srv/cad-out
      CADMESH_TOKEN_FILE: /run/secrets/cadmesh-token
    ports:
      - "50551:50551"
    volumes:
      - editor-cache:/var/lib/cadmesh
      - ./cad:/srv/cad:ro
      - ./cad-out:/srv/cad-out
    secrets:
      - cadmesh-token
    depends_on: [nats]

  farm:
    image: cadmesh:latest
    command: ["--farm"]
    deploy:
      replicas: 2
    environment:
      CADMESH_NATS: nats://nats:4222
      CADMESH_ALLOW_DIRS: /srv/cad:/srv/cad-out
      CADMESH_LISTEN: 127.0.0.1:50551
    volumes:
      - ./cad:/srv/cad:ro
      - ./cad-out:/srv/cad-out
    depends_on: [nats]

volumes:
  nats-data:
  editor-cache:

secrets:
  cadmesh-token:
    file: ./cadmesh-token
