# ymlab: the commands of the README.
#   make reproduce     set up, then run Part I (notebooks 01-07, the thesis) at full scale (QUICK=1: small parameters)
#   make beyond        Part II, notebooks 08 and 27, at full scale (08 after make reproduce; QUICK=1 as above)
#   make studies       notebooks 09-26, the studies behind Part II (hours; QUICK=1 as above)
#   make study STUDY=convergence   one study's notebooks (a folder of studies/)
#   make test          set up, then the unit tests and notebooks 01-08 at small parameters
#   make test-studies  notebooks 09-26 at small parameters and the slow numerical checks (CI runs it after make test)
#   make lab           set up, then open the notebooks in JupyterLab with the project's environment
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.ymlab-installed

.PHONY: setup reproduce beyond studies study test test-studies benchmarks lab clean-notebooks

setup: $(STAMP)

$(STAMP): environment.txt pyproject.toml
	bash tools/setup.sh "$(PYTHON)" "$(VENV)"
	touch $@

QUICK_FLAG = $(if $(filter-out 0,$(QUICK)),--quick,)

reproduce: setup
	$(PY) -m ymlab notebooks --part thesis $(QUICK_FLAG)

beyond: setup
	$(PY) -m ymlab notebooks --part beyond $(QUICK_FLAG)

studies: setup
	$(PY) -m ymlab notebooks --part studies $(QUICK_FLAG)

study: setup
	$(PY) -m ymlab notebooks --study $(STUDY) $(QUICK_FLAG)

# two workers, one file each at a time (a file's module fixtures, e.g. the notebooks' quick run, are made once)
test: setup
	$(PY) -m pytest -q -m "not studies and not slow" -n 2 --dist loadfile --durations=15

test-studies: setup
	$(PY) -m pytest -q -m "studies or slow" -n 2 --dist loadfile --durations=10

benchmarks: setup
	for b in benchmarks/*.py; do $(PY) $$b; done

lab: setup
	$(VENV)/bin/jupyter lab --notebook-dir=. notebooks/01_linear_elasticity.ipynb

clean-notebooks: setup
	$(PY) tools/strip_outputs.py notebooks/*.ipynb studies/*/*.ipynb
