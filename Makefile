# Two entry points: `make demo` (set up + run the main job) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

IMAGE      ?= biped:local
BASE_IMAGE ?= biped-base:bookworm
DOCKER_BUILD_FLAGS ?=  # more `docker build` options (the tests: --cpu-shares=2)

.PHONY: demo test venv clean docker-base docker-wheels docker-image

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e '.[view,test]'
	$(BIN)/python -c "from services.learning.lwpr.kernel import compile_now; compile_now()"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/biped demo

test: $(STAMP)
	$(BIN)/python -m pytest -q --durations=15

# The service image from local parts only (no registry): a debootstrap base and the wheels of this venv.
docker-base:
	docker/base/build.sh $(BASE_IMAGE)

docker-wheels: $(STAMP)
	$(BIN)/pip wheel --quiet -c constraints.txt --wheel-dir docker/wheels . "setuptools>=77" wheel && rm -rf docker/wheels/biped-*.whl build

docker-image: docker-base docker-wheels
	docker build --quiet $(DOCKER_BUILD_FLAGS) -f docker/Dockerfile --build-arg BASE_IMAGE=$(BASE_IMAGE) \
		--build-arg BIPED_CODE_VERSION=$$(git describe --always --dirty 2>/dev/null || echo unknown) -t $(IMAGE) .

clean:
	rm -rf $(VENV) .pytest_cache dist runs
