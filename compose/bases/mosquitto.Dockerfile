# A stand-in for eclipse-mosquitto:2 built from Debian packages (scripts/docker-bases.sh):
# the same paths (/mosquitto/config, /mosquitto/data) and the same `mosquitto` user.
ARG DEBIAN_BASE=greentwin-base/debian:bookworm
FROM ${DEBIAN_BASE}
RUN apt-get update \
 && apt-get install -y --no-install-recommends mosquitto mosquitto-clients \
 && rm -rf /var/lib/apt/lists/* \
 && mkdir -p /mosquitto/config /mosquitto/data /mosquitto/log \
 && chown -R mosquitto:mosquitto /mosquitto
EXPOSE 1883
CMD ["mosquitto", "-c", "/mosquitto/config/mosquitto.conf"]
