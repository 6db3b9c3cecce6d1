# RoadAhead: one image for the API and the worker (the same `roadahead` CLI).

# The map page's Leaflet, from the npm registry as package-lock.json pins it (never a CDN at run time).
FROM node:20-slim AS map-libraries
WORKDIR /build
COPY package.json package-lock.json ./
RUN npm ci --ignore-scripts --no-audit --no-fund

FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
RUN apt-get update && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /srv/roadahead
COPY pyproject.toml README.md alembic.ini ./
COPY estimator ./estimator
COPY app ./app
COPY migrations ./migrations
COPY --from=map-libraries /build/node_modules ./node_modules
ENV ROADAHEAD_NODE_MODULES_DIR=/srv/roadahead/node_modules
RUN pip install . && useradd --system --uid 10001 roadahead
USER roadahead
EXPOSE 8000
# serve applies pending migrations first; ROADAHEAD_* settings come from the environment.
CMD ["roadahead", "serve", "--host", "0.0.0.0", "--port", "8000"]
