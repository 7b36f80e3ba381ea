# One image for every process of the swarm (router, world, mocap bridge, leader, agents),
# installed from the project's wheelhouse, with no package registry reached from inside:
#   deploy/compose.py build                     # wheelhouse, local base image, then this
#   docker build -t swarm-formation:latest deploy          # by hand, after `compose.py wheelhouse`
#   docker build --build-arg BASE_IMAGE=python:3.11-slim-bookworm -t swarm-formation deploy
# The build context is deploy/ (deploy/.dockerignore keeps it to what is copied below).
# The entry point is `swarm`: `docker run --rm swarm-formation:latest doctor`.
#
# BASE_IMAGE is any Debian-like image with python3 (3.11, matching the wheelhouse's cp311
# wheels) and its venv module: by default the one deploy/base_image.sh makes from Debian's
# own packages, for machines where no container registry is reachable.
ARG BASE_IMAGE=swarm-base:bookworm

# --- build: install the project and its dependencies into a venv, from wheels only --------
FROM ${BASE_IMAGE} AS build
# So the build stage's leftover image can be found and pruned (deploy/compose.py).
LABEL org.swarm-formation.stage=build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python3 -m venv /opt/swarm
# The project's own wheel and every dependency's, made on the host from pyproject.toml.
COPY wheelhouse /wheels
# Extras, comma-separated (serial, dds, figures, record); the wheelhouse must hold them.
ARG EXTRAS=""
# --no-index: nothing is fetched, so the image builds the same offline, as a lab's Pis do.
RUN /opt/swarm/bin/pip install --no-index --find-links /wheels \
      "swarm-formation${EXTRAS:+[$EXTRAS]}" \
 && /opt/swarm/bin/swarm --help >/dev/null

# --- runtime: the venv and an unprivileged user, nothing else -------------------------------
FROM ${BASE_IMAGE} AS runtime
RUN groupadd --system --gid 10001 swarm \
 && useradd --system --uid 10001 --gid swarm --groups dialout --no-create-home \
      --home-dir /nonexistent --shell /usr/sbin/nologin swarm \
 && mkdir -p /runs \
 && chown swarm:swarm /runs
COPY --from=build /opt/swarm /opt/swarm
COPY zenoh/*.json5 /etc/swarm/zenoh/
COPY healthcheck.py /usr/local/lib/swarm/healthcheck.py
ENV PATH=/opt/swarm/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLCONFIGDIR=/tmp/matplotlib
# No VOLUME: it would give every container an anonymous volume that `down` may leave behind;
# the recorder mounts its run folder at /runs itself (the compose file's RUNS_DIR).
WORKDIR /runs
USER swarm
# Each swarm command handles SIGTERM itself (agents send zero to their robot on the way out).
STOPSIGNAL SIGTERM
ENTRYPOINT ["swarm"]
CMD ["--help"]
