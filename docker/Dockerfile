# One image for every helipad process: the Zenoh router (python -m services.router) and
# every service (detector, tracker, ibvs, bebop_bridge, recorder, viz).
#
# BASE_IMAGE: any Debian-like image with Python 3.11+ whose `pip` installs into the
# `python` on PATH. The official one by default; where Docker Hub cannot be reached,
# docker/dev-engine.sh makes one with debootstrap (helipad-base:bookworm-N).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# The dependencies alone first (pinned by constraints.txt), from pyproject.toml's lists:
# a change to the code rebuilds only the small layer below.
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['viz']))" > /tmp/requirements.txt \
 && pip install --no-cache-dir -c constraints.txt -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt
COPY README.md ./
COPY helipad ./helipad
COPY schemas ./schemas
COPY services ./services
RUN pip install --no-cache-dir --no-deps -c constraints.txt '.[viz]' \
 && useradd --create-home --uid 1000 helipad \
 && mkdir -p /data && chown helipad /data
USER helipad
VOLUME ["/data"]
CMD ["helipad", "--help"]
