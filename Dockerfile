# RoadAhead: one image for the API and the worker (the same `roadahead` CLI).
# The image holds the installed wheel only (the migrations ship inside it, app/migrate.py), no source tree.
ARG PYTHON_VERSION=3.11

# The map page's Leaflet, from the npm registry as package-lock.json pins it (never a CDN at run time);
# not the devDependencies (the JS linter).
FROM node:20-slim AS map-libraries
WORKDIR /build
COPY package.json package-lock.json ./
RUN npm ci --omit=dev --ignore-scripts --no-audit --no-fund

# The wheel, built from the package's sources (pyproject.toml says what goes in), with the estimator's
# C kernels (estimator/_c) compiled here: hence the compiler.
FROM python:${PYTHON_VERSION}-slim AS wheel
ENV PIP_NO_CACHE_DIR=1
RUN apt-get update && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /build
COPY pyproject.toml README.md ./
COPY estimator ./estimator
COPY roadahead_sim ./roadahead_sim
COPY app ./app
COPY migrations ./migrations
RUN pip wheel --no-deps --wheel-dir /wheels .

FROM python:${PYTHON_VERSION}-slim

# The API and the worker never simulate: the simulator's extra [sim] (numba, for `roadahead demo` and
# `roadahead simulate`, which otherwise exit 2 naming it) is left out unless built with --build-arg EXTRAS=sim.
ARG EXTRAS=""
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
RUN apt-get update && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
COPY --from=wheel /wheels /tmp/wheels
RUN wheel=$(ls /tmp/wheels/roadahead-*.whl) && pip install "${wheel}${EXTRAS:+[$EXTRAS]}" \
    && rm -rf /tmp/wheels && useradd --system --uid 10001 roadahead
COPY --from=map-libraries /build/node_modules /opt/roadahead/node_modules
ENV ROADAHEAD_NODE_MODULES_DIR=/opt/roadahead/node_modules
# The working directory holds only data: the default SQLite file (./roadahead.db) when no PostgreSQL is set.
WORKDIR /var/lib/roadahead
RUN chown roadahead /var/lib/roadahead
USER roadahead
EXPOSE 8000
# serve applies pending migrations first; ROADAHEAD_* settings come from the environment.
CMD ["roadahead", "serve", "--host", "0.0.0.0", "--port", "8000"]
