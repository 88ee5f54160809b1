# Two commands for a new user: `make run` and `make test`. Each creates .venv on a fresh
# clone. torch is installed first and pinned, so pip takes the CPU wheel on disk instead of
# pulling a multi-GB CUDA build through stable-baselines3's bare `torch` requirement.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# One BLAS/OpenMP thread per process: on a 2-core machine the small KMP solves and the
# simulator run faster without oversubscription (measured: a 1000x1000 Cholesky was 3-10x
# slower with two OpenBLAS threads while another process was busy).
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: run test venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/kgrl run --out out

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

clean:
	rm -rf $(VENV) out
