# One image for every helipad service (detector, tracker, ibvs, bebop_bridge, recorder).
# The Zenoh router is the upstream eclipse/zenoh image (see docker-compose.yml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# Dependencies first (pinned by constraints.txt) so code changes rebuild fast.
COPY pyproject.toml constraints.txt README.md ./
COPY helipad ./helipad
COPY schemas ./schemas
COPY services ./services
RUN pip install --no-cache-dir -c constraints.txt '.[viz]' \
 && useradd --create-home --uid 1000 helipad \
 && mkdir -p /data && chown helipad /data
USER helipad
VOLUME ["/data"]
CMD ["helipad", "--help"]
