# A stand-in for node:20-slim built from Debian packages (scripts/docker-bases.sh): Debian
# bookworm's Node.js (18, enough for Node-RED 4) and npm, and the same `node` user (uid 1000).
ARG DEBIAN_BASE=greentwin-base/debian:bookworm
FROM ${DEBIAN_BASE}
RUN apt-get update \
 && apt-get install -y --no-install-recommends nodejs npm \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --uid 1000 --create-home --shell /bin/bash node
# The CA bundle docker-bases.sh copied from the host (npm does not read the system store).
ENV NODE_EXTRA_CA_CERTS=/etc/ssl/certs/ca-certificates.crt
CMD ["node"]
