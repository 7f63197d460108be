# Generated from deploy/profiles.toml by `uavugv up --compose > deploy/docker-compose.yml`; do not edit by hand
# (tests/test_launcher_compose.py fails when the two disagree).
#
#   docker compose -f deploy/docker-compose.yml --profile all up        # = uavugv up --profile all
#   docker compose -f deploy/docker-compose.yml --profile all-camera up # = uavugv up --profile all --source camera
#
# The camera reads UAVUGV_CAMERA_SOURCE (a path under /app/data, mounted from ./data, or a device index).
# The gateway is published on the host's loopback only, like `uavugv up`.

x-uavugv: &uavugv
  image: uavugv:latest
  build: {context: .., dockerfile: deploy/Dockerfile}
  restart: on-failure
  environment:
    UAVUGV_VEHICLE: ${UAVUGV_VEHICLE:-uav1}
    UAVUGV_CAMERA_SOURCE: ${UAVUGV_CAMERA_SOURCE:-}
  volumes:
    - ../data:/app/data:ro

services:
  router:
    <<: *uavugv
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["127.0.0.1:7447:7447"]

  camera:
    <<: *uavugv
    command: ["run", "camera", "--camera", "c1", "--connect", "tcp/router:7447"]
    profiles: ["drone-camera", "all-camera"]
    depends_on: [router]

  sim:
    <<: *uavugv
    command: ["run", "sim", "--connect", "tcp/router:7447"]
    profiles: ["drone", "all"]
    depends_on: [router]

  detector:
    <<: *uavugv
    command: ["run", "detector", "--connect", "tcp/router:7447"]
    profiles: ["ground-camera", "ground", "all-camera", "all"]
    depends_on: [router]

  heading:
    <<: *uavugv
    command: ["run", "heading", "--connect", "tcp/router:7447"]
    profiles: ["drone-camera", "drone", "all-camera", "all"]
    depends_on: [router]

  collision:
    <<: *uavugv
    command: ["run", "collision", "--connect", "tcp/router:7447"]
    profiles: ["drone-camera", "drone", "all-camera", "all"]
    depends_on: [router]

  landing:
    <<: *uavugv
    command: ["run", "landing", "--connect", "tcp/router:7447"]
    profiles: ["drone-camera", "drone", "all-camera", "all"]
    depends_on: [router]

  controller:
    <<: *uavugv
    command: ["run", "controller", "--connect", "tcp/router:7447"]
    profiles: ["drone-camera", "drone", "all-camera", "all"]
    depends_on: [router]

  gateway:
    <<: *uavugv
    command: ["run", "gateway", "--connect", "tcp/router:7447", "--host", "0.0.0.0", "--port", "8080"]
    profiles: ["ground-camera", "ground", "all-camera", "all"]
    depends_on: [router]
    ports: ["127.0.0.1:8080:8080"]
