# Coarse-graining DEM soil fields.  Every target installs what it needs, idempotently.
SHELL      := /bin/bash
PY_BOOT    ?= python3
VENV       ?= .venv
PY         := $(VENV)/bin/python
STAMP      := $(VENV)/.installed
SUDO       := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DEB_PKGS   ?= liggghts yade paraview python3-paraview openmpi-bin
SIZE       ?= full
ALSO       ?=
ENGINE     ?= liggghts
NP         ?= 2
WORKERS    ?= 1
SAME_SAMPLE ?=
RESULTS    ?= results
RUNS       ?= runs
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1

.PHONY: help deb venv test coverage bench bench-boundary bench-scale bench-e2e iso-test iso-cubic-test gravity-test gravity-cubic-test \
        triax-test shear-test all-tests sim-times wheel-test wheel-slip packings table1 records clean

help:
	@echo "make iso-test      isotropic compression test (i), end to end (SIZE=full|small)"
	@echo "make test          unit + smoke tests (pytest)"
	@echo "make coverage      the tests under coverage; analysis, references, metrics >= 90 %"
	@echo "make wheel-test    loaded, driven wheel on cohesive soil; fields under the wheel"
	@echo "make wheel-slip    the wheel at SLIPS=0.05,0.1,0.2: sinkage, traction, torque against slip"
	@echo "make packings      PACKING_TESTS=iso on other packings (SEEDS=...): Table 1's spread over packings"
	@echo "make sim-times     every test at small size on both engines: sims/yade/README.md's run times"
	@echo "make table1        Table 1 from the runs in RESULTS (ALSO=records/full: the committed runs too)"
	@echo "make records       the runs' metrics.json into records/SIZE/ (Table 1's committed sources)"
	@echo "make bench         field-loop benchmark (103 823 particles, 304 842 contacts, 50^3 grid)"
	@echo "make bench-scale   frames/s on 1 and 2 Dask workers; 1x, 8x, 27x frame sizes"
	@echo "make bench-e2e     cg fields end to end from text dumps: start-up, read, loops, write"
	@echo "make bench-boundary  README's near-wall tables: accuracy and cost of the corrections"

# Debian packages (LIGGGHTS engine, ParaView for the pvpython check); skipped when present
deb:
	@missing=""; for p in $(DEB_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; t0=$$(date +%s); \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null \
	  || exit $$?; echo "Debian packages installed in $$(( $$(date +%s) - t0 )) s"; \
	fi

$(STAMP): pyproject.toml
	@t0=$$(date +%s); set -e; test -x $(PY) || $(PY_BOOT) -m venv $(VENV); \
	echo "$(PY) -m pip install -e '.[test,dask,pipelines,netcdf]'"; \
	$(PY) -m pip install -q --upgrade pip; \
	$(PY) -m pip install -q -e '.[test,dask,pipelines,netcdf]'; \
	touch $@; echo "venv $(VENV) built in $$(( $$(date +%s) - t0 )) s"

venv: $(STAMP)

test: deb venv
	@$(PY) -m pytest -q tests; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# line coverage of the analysis behind Table 1 under the whole test suite (each file >= 90 %)
COVER_FILES ?= pipelines/analysis.py pipelines/references.py pipelines/metrics.py
coverage: deb venv
	@$(PY) -m coverage run --source=cg,pipelines -m pytest -q tests; rc=$$?; [ $$rc -eq 0 ] || exit $$rc
	@$(PY) -m coverage report -m --include="$$(echo $(COVER_FILES) | tr ' ' ',')"
	@for f in $(COVER_FILES); do $(PY) -m coverage report --include=$$f --fail-under=90 >/dev/null \
	  || { echo "coverage of $$f below 90 %"; exit 1; }; done

bench: venv
	$(PY) -m cg.bench --readme README.md

# the near-wall tables of README.md: accuracy (deterministic) and cost (this machine, now)
bench-boundary: venv
	$(PY) -m cg.validation --cost --readme README.md

bench-scale: venv
	$(PY) -m cg.bench_scale --readme README.md

# issue 14: cg fields end to end on the bench lattice as LIGGGHTS text dumps (start-up, read, loops, write)
bench-e2e: venv
	$(PY) -m cg.bench_e2e --readme README.md

# --- thesis test suite (pipelines/) ------------------------------------------------------
iso-test iso-cubic-test gravity-test gravity-cubic-test triax-test shear-test: deb venv
	$(PY) -m pipelines.run $(@:-test=) --size $(SIZE) --engine $(ENGINE) --np $(NP) \
	      --workers $(WORKERS) --runs $(RUNS) --results $(RESULTS) $(if $(SAME_SAMPLE),--same-sample) \
	      $(if $(filter iso-test:full:liggghts,$@:$(SIZE):$(ENGINE)),--readme README.md)

wheel-test: deb venv
	$(PY) -m pipelines.wheel --size $(SIZE) --np $(NP) --runs $(RUNS) --results $(RESULTS)

SLIPS ?= 0.05,0.1,0.2
wheel-slip: deb venv
	$(PY) -m pipelines.wheel --size $(SIZE) --np $(NP) --runs $(RUNS) --results $(RESULTS) --slips $(SLIPS)

all-tests: iso-test iso-cubic-test gravity-test gravity-cubic-test triax-test shear-test
	$(PY) -m pipelines.table1 --results $(RESULTS) --size $(SIZE)

# Table 1's spread over packings: the random-sample tests again on other packings, each
# inserted with its own seed (primes > 10000, none of the particle templates' 15485863,
# 15485867, 32452843, 49979687), in $(RUNS)/packings/<seed> and $(RESULTS)/packings/<seed>
SEEDS ?= 67867967 67867979
PACKING_TESTS ?= iso
packings: deb venv
	@bad="$(filter-out iso gravity triax shear,$(PACKING_TESTS))"; if [ -n "$$bad" ]; then \
	  echo "make packings: PACKING_TESTS takes random-sample tests (iso gravity triax shear), not: $$bad"; exit 2; fi
	@for s in $(SEEDS); do for t in $(PACKING_TESTS); do \
	  echo "packing $$s: $$t"; \
	  $(PY) -m pipelines.run $$t --size $(SIZE) --np $(NP) --workers $(WORKERS) --vars "-var SEED $$s" \
	        --runs $(RUNS)/packings/$$s --results $(RESULTS)/packings/$$s || exit $$?; done; done
	$(PY) -m pipelines.table1 --results $(RESULTS) --size $(SIZE)

# sims/yade/README.md's run-time table: every test at SIZE=small on both engines (runs that
# exist are reused), then the cost table of those runs written into its sim-cost-small block
SIM_TIMES_TESTS ?= iso iso-cubic gravity gravity-cubic triax shear
sim-times: deb venv
	@for e in liggghts yade; do for t in $(SIM_TIMES_TESTS); do echo "sim-times: $$e $$t"; \
	  $(PY) -m pipelines.run $$t --size small --engine $$e --np 1 --runs $(RUNS) --results $(RESULTS) \
	        --no-figures -q || exit $$?; done; done
	$(PY) -m pipelines.table1 --results $(RESULTS) --size small --cost-readme sims/yade/README.md

# Table 1 of the thesis from whatever tests have been run (results/table1.md); ALSO=records/full
# takes the tests not in $(RESULTS) from the committed records of earlier runs
table1: venv
	$(PY) -m pipelines.table1 --results $(RESULTS) $(addprefix --also ,$(ALSO)) --size $(SIZE)

# the metrics.json of the runs in $(RESULTS) into records/$(SIZE)/ (committed: Table 1's sources)
records: venv
	$(PY) -m pipelines.records --results $(RESULTS) --size $(SIZE)

clean:
	rm -rf $(RESULTS) .pytest_cache
