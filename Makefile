# Two commands set everything up on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,fmi,plc,rao]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dhkit run --robot knuckle --no-keyboard --sea hs=2.5,tp=9  # the crane on its vessel, compensating

test: $(STAMP)
	bash scripts/ensure-chromium.sh
	$(PY) -m pytest -q -n 2 --dist worksteal --durations=25  # two xdist workers (an idle one takes tests from the other), the 25 slowest printed

bench: $(STAMP)
	$(PY) benchmarks/fk.py
	$(PY) benchmarks/ik_grid.py --quick --no-peers
	$(PY) benchmarks/loop.py

lint: $(STAMP)
	$(PY) -m pip install --quiet ruff
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
