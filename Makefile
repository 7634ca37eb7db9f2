# make test  - create .venv if missing, install the project with its test tools and the train
#              extra (torch CPU, for the ONNX parity tests), run the tests
# make demo  - create .venv if missing, install the project, run the main job (edge demo)
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test demo clean test-data

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,train]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/edge demo --out demo-out

test-data: $(STAMP)
	$(PY) scripts/make_test_recordings.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache .hypothesis
