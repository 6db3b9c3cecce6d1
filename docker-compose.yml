# The scaled deployment: API (stateless, scale with --scale api=N behind a balancer),
# Celery workers on Redis, PostgreSQL as the source of truth.
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: roadahead
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: roadahead
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U roadahead"]
      interval: 5s
      retries: 10

  redis:
    image: redis:7
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  api:
    build: .
    command: ["roadahead", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: &env
      ROADAHEAD_DATABASE_URL: postgresql+psycopg://roadahead:${POSTGRES_PASSWORD}@postgres:5432/roadahead
      ROADAHEAD_BROKER_URL: redis://redis:6379/0
      ROADAHEAD_ADMIN_TOKEN: ${ROADAHEAD_ADMIN_TOKEN:?set ROADAHEAD_ADMIN_TOKEN}
    ports:
      - "8000:8000"
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      retries: 6

  worker:
    build: .
    command: ["roadahead", "worker", "--concurrency", "2"]
    environment: *env
    depends_on:
      api: {condition: service_started}
      redis: {condition: service_healthy}
    deploy:
      replicas: 2

volumes:
  pgdata:
