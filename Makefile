# Two commands set everything up from nothing: `make demo` and `make test`.
# The repository is a colcon workspace: src/ holds the ROS 2 packages (excavator_payload,
# ament_python, and its interface package beside it).
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out
PKG    := src/excavator_payload
MSGS   := src/excavator_payload_msgs
# The interface package, built with colcon into install/ against the venv's Jazzy wheels
# (AMENT_PREFIX_PATH: the wheels install their ament index and CMake configs into the venv).
MSGS_STAMP := install/excavator_payload_msgs/.built-stamp
MSGS_ENV   := AMENT_PREFIX_PATH=$(abspath $(VENV)) CMAKE_PREFIX_PATH=$(abspath $(VENV))
MSGS_CMAKE := -DPython3_EXECUTABLE=$(abspath $(BIN))/python -DCMAKE_BUILD_TYPE=Release \
              -DBUILD_TESTING=OFF -DCMAKE_PROJECT_INCLUDE=$(abspath $(MSGS))/cmake/jazzy_wheels.cmake

.PHONY: all venv check lint typecheck layers test test-fast demo bench bags clean

all: test

# The package is byte-compiled as an installed one is (pip, colcon build): an editable install is
# not, and with PYTHONDONTWRITEBYTECODE set every command and node start would compile it again.
$(STAMP): requirements.txt requirements-lock.txt $(PKG)/setup.py $(PKG)/setup.cfg $(PKG)/package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt -c requirements-lock.txt 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e $(PKG) 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	$(BIN)/python -m compileall -q $(PKG)/excavator_payload
	touch $(STAMP)

# Build the messages, then make them importable from the venv with nothing sourced: a .pth
# for the Python package and, for its typesupport libraries (rosidl_typesupport_c dlopens them
# by name), a ros_*.libs link that the wheels' bootstrapper puts on LD_LIBRARY_PATH.
$(MSGS_STAMP): $(STAMP) $(MSGS)/package.xml $(MSGS)/CMakeLists.txt $(MSGS)/cmake/jazzy_wheels.cmake $(wildcard $(MSGS)/msg/*.msg)
	mkdir -p log
	$(MSGS_ENV) $(BIN)/colcon --log-base log build --paths $(MSGS) --build-base build --install-base install \
	    --cmake-args $(MSGS_CMAKE) > log/excavator_payload_msgs.log 2>&1 \
	    || { cat log/excavator_payload_msgs.log; exit 1; }
	site=$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))') && \
	    pkgs=$$(echo $(abspath install/excavator_payload_msgs)/lib/python3*/site-packages) && \
	    test -d "$$pkgs" && echo "$$pkgs" > "$$site/excavator_payload_msgs.pth" && \
	    ln -sfn $(abspath install/excavator_payload_msgs/lib) "$$site/ros_excavator_payload_msgs.libs"
	touch $@

venv: $(STAMP) $(MSGS_STAMP)

# Lint, layers and types, configured at the root (ruff.toml, .importlinter, mypy.ini). `test`
# and `test-fast` run `check` first.
check: lint layers typecheck

lint: $(STAMP)
	$(BIN)/ruff check src benchmarks

typecheck: $(STAMP) $(MSGS_STAMP)
	$(BIN)/mypy

layers: $(STAMP)
	$(BIN)/lint-imports

test: $(STAMP) $(MSGS_STAMP) check
	$(BIN)/python -m pytest -q -p no:cacheprovider $(PKG)/test

# The unit subset: no DDS (the `dds` marker), nothing slow (`slow`: colcon builds, CLI runs over
# the shipped bags, simulations); under a minute on two cores.
test-fast: $(STAMP) $(MSGS_STAMP) check
	$(BIN)/python -m pytest -q -p no:cacheprovider -m 'not dds and not slow' $(PKG)/test

demo: $(STAMP) $(MSGS_STAMP)
	$(BIN)/excavator-payload demo --out $(OUT)/demo

bench: $(STAMP) $(MSGS_STAMP)
	$(BIN)/python benchmarks/generalisation.py --out $(OUT)/bench
	$(BIN)/python benchmarks/bench.py --out $(OUT)/bench
	$(BIN)/python benchmarks/fault_soak.py --out $(OUT)/bench/fault_soak

bags: $(STAMP)
	$(BIN)/python -m excavator_payload.simulation.reference --machine $(PKG)/config/machine.yaml --out $(PKG)/bags

clean:
	rm -rf $(VENV) build install log $(OUT) $(PKG)/*.egg-info
