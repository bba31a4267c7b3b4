# Two graspose replicas sharing one Redis pose memory.
#   docker compose -f docker/compose.yaml up --build
# REST on :8081 and :8082, gRPC on :50051 and :50052.
services:
  redis:
    image: redis:7
    command: ["redis-server", "--save", "", "--appendonly", "no", "--maxmemory", "512mb",
              "--maxmemory-policy", "allkeys-lru"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 2s
      retries: 10

  graspose-a: &replica
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      GRASPOSE_REDIS_URL: redis://redis:6379/0
      GRASPOSE_WORKERS: "1"
      # API keys per robot cell, from the host's environment (never written here):
      #   GRASPOSE_API_KEYS='cellA=<key>,cellB=<key>' docker compose ... up
      # Empty or unset: no access control.
      GRASPOSE_API_KEYS: ${GRASPOSE_API_KEYS:-}
    depends_on:
      redis:
        condition: service_healthy
    ports: ["8081:8080", "50051:50051"]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2).status == 200 else 1)"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 20s

  graspose-b:
    <<: *replica
    ports: ["8082:8080", "50052:50051"]
