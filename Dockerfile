# One image for the five greentwin services; the service is chosen by the command
# (`python -m services.<name>`), exactly as `greentwin up` starts them.
#
# The bases are build arguments: with a registry the official images are used; without one
# scripts/docker-bases.sh builds stand-ins from Debian packages (docs/deployment.md).
ARG PYTHON_BASE=python:3.11-slim
ARG NODE_BASE=node:20-slim

# The twin's page serves three.js and swagger-ui from its own node_modules (no CDN).
FROM ${NODE_BASE} AS web
WORKDIR /web
COPY services/twin_state/web/package.json services/twin_state/web/package-lock.json ./
RUN npm ci --omit=dev --no-audit --no-fund

FROM ${PYTHON_BASE}
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
# torch must be the CPU build: PyPI's default torch is a CUDA build of several GB. The default
# takes it from PyTorch's CPU wheel index; without that index pass a wheel folder or URL
# (--build-arg PIP_FIND_LINKS=… PIP_EXTRA_INDEX_URL=, as scripts/compose-smoke.sh does).
ARG PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu
ARG PIP_FIND_LINKS=""
ARG TORCH=torch==2.13.0+cpu
# The twin's SQLite volume and the arm commander's latch volume are created from these
# directories, so they belong to the service user.
RUN useradd --create-home --uid 10001 greentwin \
 && mkdir -p /var/lib/greentwin /var/lib/greentwin-arm \
 && chown greentwin:greentwin /var/lib/greentwin /var/lib/greentwin-arm
WORKDIR /app
# Dependencies first, in their own layers, so that a code change rebuilds in seconds: torch
# (the largest), then the project's dependencies resolved from pyproject.toml alone.
# (The ARGs reach pip as its PIP_* environment during these RUNs only.)
RUN pip install "$TORCH"
COPY pyproject.toml ./
RUN mkdir -p shared services && touch README.md shared/__init__.py services/__init__.py \
 && pip install ".[all]" && pip uninstall -y greentwin \
 && rm -rf build *.egg-info README.md shared services
COPY README.md ./
COPY shared ./shared
COPY services ./services
COPY mosquitto ./mosquitto
COPY --from=web /web/node_modules ./services/twin_state/web/node_modules
RUN pip install --no-deps -e . && python -c "import torch; assert torch.__version__.endswith('+cpu'), torch.__version__"
USER greentwin
# Serial devices (glove, arm board) are passed in with `devices:`; the user must be in the
# device's group (dialout) on the host, mapped with `group_add`.
ENTRYPOINT []
CMD ["python", "-m", "services.twin_state"]
