# make test  - create .venv if missing, install the project with its test tools, the tools and
#              sim extras and the train extra (torch CPU, for the ONNX parity tests), run the
#              tests (tests/test_layers.py runs lint-imports on the layer contracts)
# make demo  - create .venv if missing, install the project with what edge demo needs (the sim
#              and tools extras), run the main job (edge demo)
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO   := $(VENV)/.installed-demo

.PHONY: test demo clean test-data

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,train,tools,sim]'
	touch $(STAMP) $(DEMO)

$(DEMO): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[sim,tools,mapping]'
	touch $(DEMO)

test: $(STAMP)
	$(PY) -m pytest

demo: $(DEMO)
	$(VENV)/bin/edge demo --out demo-out

test-data: $(STAMP)
	$(PY) scripts/make_test_recordings.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache .hypothesis
