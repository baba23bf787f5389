# handkit — the two quickstart commands are `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.handkit-installed
DEMO_RUNS ?= runs/demo_pose3d
PYTEST_ARGS ?=

.PHONY: install demo test test-slow bench clean-runs

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# Synthetic data -> four-way 3DHandPoseNet ablation on the CPU preset -> reports/pose3d_ablation.md
demo: install
	$(BIN)/handkit-data synth --out data/synth_crops_128_n3000_s0_tilt40 --n 3000 --seed 0 --kind crops --size 128 --max-tilt 40
	rm -rf $(DEMO_RUNS)
	$(BIN)/handkit-train -m experiment=pose3d_baseline,pose3d_cascade,pose3d_bone,pose3d_full preset=cpu \
		hydra.sweep.dir=$(DEMO_RUNS)
	$(BIN)/handkit-report ablation $(DEMO_RUNS) --out reports/

test: install
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

test-slow: install
	$(BIN)/python -m pytest -q -m slow $(PYTEST_ARGS)

bench: install
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean-runs:
	rm -rf runs/
