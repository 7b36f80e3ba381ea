# syntax=docker/dockerfile:1
# One image for every process of the swarm (router, world, mocap bridge, leader, agents),
# built from the project's own pyproject.toml. From the repository root:
#   docker build -f deploy/Dockerfile -t swarm-formation:latest .
#   docker build -f deploy/Dockerfile --build-arg EXTRAS=serial -t swarm-formation:serial .
# The entry point is `swarm`: `docker run --rm swarm-formation:latest doctor`.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# --- build: install the project and its dependencies into a venv ---------------------------
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/swarm
WORKDIR /src
# Only what the wheel is built from: the metadata first, then the packages it lists.
COPY pyproject.toml README.md ./
COPY swarm ./swarm
COPY agent ./agent
COPY leader ./leader
COPY mocap_bridge ./mocap_bridge
COPY tb3_driver ./tb3_driver
COPY sim ./sim
COPY doctor ./doctor
# Extras, comma-separated (serial, dds, figures, record); none for the simulated swarm.
ARG EXTRAS=""
# Every dependency has a binary wheel for amd64 and arm64, so no compiler is needed;
# a non-editable install leaves nothing in the venv that points back at /src.
RUN /opt/swarm/bin/pip install "/src${EXTRAS:+[$EXTRAS]}" \
 && /opt/swarm/bin/swarm --help >/dev/null

# --- runtime: the venv and an unprivileged user, nothing else -------------------------------
FROM ${PYTHON_IMAGE} AS runtime
RUN groupadd --system --gid 10001 swarm \
 && useradd --system --uid 10001 --gid swarm --groups dialout --no-create-home \
      --home-dir /nonexistent --shell /usr/sbin/nologin swarm \
 && mkdir -p /runs \
 && chown swarm:swarm /runs
COPY --from=build /opt/swarm /opt/swarm
COPY deploy/zenoh/*.json5 /etc/swarm/zenoh/
ENV PATH=/opt/swarm/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1
VOLUME /runs
WORKDIR /runs
USER swarm:swarm
# Each swarm command handles SIGTERM itself (agents send zero to their robot on the way out).
STOPSIGNAL SIGTERM
ENTRYPOINT ["swarm"]
CMD ["--help"]
