# fisheye occupancy on one edge box: a Zenoh router and the daemon, a client of it.
#   cd deploy && docker compose up -d --build
#   open http://BOX:8080/                      (dashboard)
#   OCCUPANCY_TOKEN=... docker compose up -d   (a bearer token for the API)
#   docker compose --profile aggregate up -d   (site totals on :8090, see aggregate.example.yaml)
name: occupancy

services:
  zenoh-router:
    # Keep the router's version in step with eclipse-zenoh in the daemon's image (pyproject.toml).
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--listen", "tcp/[::]:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447/tcp"             # other boxes, the aggregator and Zenoh clients connect here

  occupancy:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: fisheye-occupancy:0.1.0
    restart: unless-stopped
    depends_on:
      - zenoh-router
    # The image's own command plus the router endpoint (the daemon keeps retrying until it is up).
    command: ["serve", "--config", "/etc/occupancy/config.yaml", "--http", "0.0.0.0:8080",
              "--data-dir", "/var/lib/occupancy", "--zenoh-connect", "tcp/zenoh-router:7447"]
    environment:
      OCCUPANCY_TOKEN: "${OCCUPANCY_TOKEN:-}"
    ports:
      - "8080:8080"
    volumes:
      - ./compose.config.yaml:/etc/occupancy/config.yaml:ro
      - occupancy-data:/var/lib/occupancy
    stop_grace_period: 10s

  aggregate:
    profiles: ["aggregate"]
    image: fisheye-occupancy:0.1.0
    restart: unless-stopped
    depends_on:
      - zenoh-router
    command: ["aggregate", "--config", "/etc/occupancy/aggregate.yaml",
              "--zenoh-connect", "tcp/zenoh-router:7447", "--http", "0.0.0.0:8090"]
    healthcheck:
      test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8090/api/v1/health', timeout=4).status == 200 else 1)"]
      interval: 30s
      timeout: 5s
    ports:
      - "8090:8090"
    volumes:
      - ./aggregate.example.yaml:/etc/occupancy/aggregate.yaml:ro

volumes:
  occupancy-data: {}
