# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned: a bare `torch` would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/speakerloc demo

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .import_linter_cache

# --- YARP body: opt-in real-peer tests (issue 8) ---------------------------------------------
# `make test-yarp` builds a real YARP 3.5 peer (yarpserver + official Python bindings) from
# PyPI's yarp-middleware sdist into .venv-yarp (once: 23 min measured on 2 shared cores), then runs
# tests/yarp against it inside a private network namespace (loopback only).
# The plain `make test` skips tests/yarp (they are opt-in and need the peer).
.PHONY: test-yarp yarp-peer clean-yarp

yarp-peer:
	PYTHON=$(PYTHON) bash tools/yarp/install_peer.sh

test-yarp: $(STAMP) yarp-peer
	$(BIN)/ruff check src/speakerloc/robot/yarp tests/test_yarp_wire.py tests/test_yarp_robot.py tests/yarp
	$(BIN)/python -m pytest -q tests/test_yarp_wire.py tests/test_yarp_robot.py
	SPEAKERLOC_TEST_YARP=1 bash tools/yarp/run_isolated.sh $(BIN)/python -m pytest -q -m yarp -p no:cacheprovider tests/yarp

clean-yarp:
	rm -rf .venv-yarp
