# A stand-in for python:3.11-slim built from Debian packages, for hosts that reach Debian's
# archive and PyPI but no image registry (scripts/docker-bases.sh). Debian bookworm's python3
# is 3.11; a venv on PATH gives the same `python` and `pip` as the official image.
ARG DEBIAN_BASE=greentwin-base/debian:bookworm
FROM ${DEBIAN_BASE}
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/* \
 && python3 -m venv /usr/local/python
ENV PATH=/usr/local/python/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    LANG=C.UTF-8 \
    PIP_CERT=/etc/ssl/certs/ca-certificates.crt
CMD ["python3"]
