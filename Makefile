# Two entry points: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[all,test]"
	# AHFD's kernels, compiled once for this machine (else the first process that needs them does it).
	$(BIN)/python -c "from ahfd._kernels.compiled import prepare; print('kernels:', prepare(retry=True))" \
		|| echo "kernels: not compiled ahead of time; numba compiles them just in time"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ahfd demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/python benchmarks/homography_pairs.py --methods ahfd,ahfd-binary,sift,orb

clean:
	rm -rf $(VENV) build *.egg-info
