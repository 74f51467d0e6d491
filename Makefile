# Two commands a newcomer needs: `make run` and `make test`.
# Both create (or reuse) the project's own virtual environment in .venv, installed from the
# lock file (requirements.lock: every direct and transitive dependency pinned). `make lock`
# regenerates it from the ranges in pyproject.toml.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock

.PHONY: run test lint bench venv lock clean

venv: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or: make PYTHON=python3 ...)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24"
	$(PY) -m pip install -q -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

# `make run` resumes the objects already done with the same settings and package versions and
# redoes the others (--overwrite: after a pull that changed the settings' fingerprint, e.g.
# the screen's rules, instead of stopping on the old folder).
# `make run` keeps its compiled steps in this checkout (JAX's persistent compilation cache: the
# same executables, so the same results); a second run skips the ~3 min of compilation on
# 2 cores. TF_CPP_MIN_LOG_LEVEL=3 drops XLA:CPU's spurious "machine type" error lines on every
# cache hit (jax 0.8.3; the folder is only read on the machine that wrote it).
JAX_CACHE ?= .cache/jax

run: $(STAMP)
	JAX_COMPILATION_CACHE_DIR=$(JAX_CACHE) TF_CPP_MIN_LOG_LEVEL=3 \
	  $(PY) -m graspd_jax.sweep --bundled --out results/bundled --grasps 8 --steps 600 --collision-every 4 \
	    --held-terms self_collision --select-every 4 --overwrite

test: $(STAMP) lint
	$(PY) -m pytest -q -n 2 --dist loadfile --durations=25

lint: $(STAMP)
	$(VENV)/bin/ruff check graspd_jax tests benchmarks examples

bench: $(STAMP)
	$(PY) benchmarks/throughput.py

# Regenerate the lock (needs network): every platform, Python >= 3.11, dev extra included.
lock: $(STAMP)
	$(PY) -m pip install -q "uv==0.13.15"
	$(VENV)/bin/uv pip compile pyproject.toml --extra dev --universal --python-version 3.11 \
	  --index-url https://pypi.org/simple -o $(LOCK)

clean:
	rm -rf $(VENV) results .pytest_cache $(JAX_CACHE)
