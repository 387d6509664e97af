# ymlab: the two commands of the README.
#   make reproduce   set up, then run notebooks 01 -> 0N with full-scale defaults (QUICK=1: small parameters)
#   make test        set up, then run the tests (they execute every notebook with small parameters)
#   make lab         set up, then open the notebooks in JupyterLab with the project's environment
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.ymlab-installed

.PHONY: setup reproduce test benchmarks lab clean-notebooks

setup: $(STAMP)

$(STAMP): environment.txt pyproject.toml
	bash tools/setup.sh "$(PYTHON)" "$(VENV)"
	touch $@

reproduce: setup
	$(PY) -m ymlab notebooks $(if $(filter-out 0,$(QUICK)),--quick,)

test: setup
	$(PY) -m pytest -q

benchmarks: setup
	for b in benchmarks/*.py; do $(PY) $$b; done

lab: setup
	$(VENV)/bin/jupyter lab notebooks/

clean-notebooks: setup
	$(PY) tools/strip_outputs.py notebooks/*.ipynb
