# One image for every biped service and the router; the command picks which (`biped service NAME`,
# `biped router`). Build from the repository root (compose does: context ..):
#   docker build -f docker/Dockerfile .                                              # python:3.11-slim, PyPI
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=biped-base:bookworm .   # offline: make docker-image
# BASE_IMAGE: a Debian-like image with python3 (3.11) and its venv module. dartpy needs libGL.so.1 and
# libX11.so.6: installed with apt unless the base has them. docker/wheels: the wheels of an offline install
# (`make docker-wheels`); when it holds none, pip uses PyPI. Either way constraints.txt pins the versions.
ARG BASE_IMAGE=python:3.11-slim

# --- build: the virtual environment, dependencies first (a layer a code change does not rebuild) ---
FROM ${BASE_IMAGE} AS build
COPY docker/wheels/ /tmp/wheels/
COPY pyproject.toml constraints.txt /tmp/
RUN python3 -m venv /opt/venv \
    && if ls /tmp/wheels/*.whl >/dev/null 2>&1; then offline="--no-index --find-links /tmp/wheels"; fi \
    && python3 -c "import tomllib; print(*tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies'], sep='\n')" \
        > /tmp/requirements.txt \
    && /opt/venv/bin/pip install --no-cache-dir $offline -c /tmp/constraints.txt -r /tmp/requirements.txt \
        "setuptools>=77" wheel
COPY pyproject.toml README.md /src/
COPY interfaces /src/interfaces
COPY model /src/model
COPY services /src/services
COPY plant /src/plant
COPY orchestrator /src/orchestrator
COPY bench /src/bench
RUN /opt/venv/bin/pip install --no-cache-dir --no-deps --no-build-isolation /src \
    && /opt/venv/bin/python -c "from services.learning.lwpr.kernel import compile_now; compile_now()"

# --- the image: the base, dartpy's system libraries, the environment ---
FROM ${BASE_IMAGE}
ARG BIPED_CODE_VERSION=unknown
RUN if ! ldconfig -p | grep -q 'libGL.so.1 ' || ! ldconfig -p | grep -q 'libX11.so.6 '; then \
        apt-get update && apt-get install -y --no-install-recommends libgl1 libx11-6 \
        && rm -rf /var/lib/apt/lists/*; \
    fi
COPY --from=build /opt/venv /opt/venv
COPY campaigns /opt/biped/campaigns
RUN /opt/venv/bin/python -c "import dartpy, zenoh, msgspec"
WORKDIR /opt/biped
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1 BIPED_CODE_VERSION=${BIPED_CODE_VERSION} \
    BIPED_ZENOH_CONNECT=tcp/router:7447 BIPED_ROBOT=r0 BIPED_TIMING=realtime \
    BIPED_RUN_DIR=/opt/biped/runs BIPED_LEARNING_DIR=/opt/biped/models
ENTRYPOINT ["biped"]
CMD ["--help"]
