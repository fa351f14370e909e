# `make run` and `make test` do all the set-up on a fresh Debian machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup run test lint lock clean report-png

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt harness/system-deps.sh
	sh harness/system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[pocl,dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/denoisebench run --preset quick

test: $(STAMP)
	$(BIN)/python -m pytest -q

# docs/report.png from a current report: a smoke run of two built-in scenes, as a browser shows it at 1600 px.
report-png: $(STAMP)
	$(BIN)/denoisebench run --preset smoke --scenes cornell,room --out results/report-png --force --no-progress
	$(BIN)/python -m denoisebench.reports.screenshot results/report-png/report.html docs/report.png

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# Re-resolve the pinned versions in a scratch venv (run after changing dependencies).
lock:
	rm -rf .lock-venv && $(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install -q --upgrade pip
	.lock-venv/bin/python -m pip install -q '.[pocl,dev]'
	.lock-venv/bin/python -m pip freeze --exclude-editable | grep -v '^denoisebench' > constraints.txt
	rm -rf .lock-venv build

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache
