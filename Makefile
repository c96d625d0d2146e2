# Attrition toolchain. Two commands matter: `make demo` and `make test`.
# Both depend on `make setup`, which is idempotent.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
PYSTAMP := $(VENV)/.installed
NUMBA_STAMP := $(VENV)/.numba-warm
EXT_BUILD := cfd_dem_cases/liggghts_ext/build
EXT_STAMP := $(EXT_BUILD)/.built
export WM_PROJECT_DIR ?= /usr/share/openfoam
export MPLBACKEND := Agg

.PHONY: setup system python ext test test-fast test-cluster demo bench validate calibrate machine-functions clean

setup: system python ext

system:
	@bash tools/setup_system.sh

python: $(PYSTAMP) $(NUMBA_STAMP)
$(PYSTAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	@$(PY) -m pip install -q --upgrade pip
	@$(PY) -m pip install -q -e '.[dev]'
	@touch $@
# the numba Monte Carlo kernel compiled once into its cache (predictor/_warm.py: a tiny run of each example),
# again when the engine changes: the first `predictor run` then loads it (~0.3 s) instead of compiling (~8 s)
$(NUMBA_STAMP): $(PYSTAMP) predictor/odba.py predictor/odba_kernel.py predictor/rng_streams.py
	@$(PY) -m predictor._warm
	@touch $@

ext: $(EXT_STAMP)
$(EXT_STAMP): $(wildcard cfd_dem_cases/liggghts_ext/*.txt cfd_dem_cases/liggghts_ext/*.sh cfd_dem_cases/liggghts_ext/src/*)
	@bash cfd_dem_cases/liggghts_ext/build.sh

# the cluster tests (a real single-node SLURM, about 3 min) run in make test-cluster, not here
test: setup
	$(PY) -m pytest -m "not cluster"

test-fast: setup
	$(PY) -m pytest -m "not slow"

# the sweep through the SLURM profile on a single-node SLURM started for the test (docs/cluster.md):
# installs slurm-wlm and munge (tools/setup_cluster.sh, idempotent), needs root
test-cluster: setup
	@bash tools/setup_cluster.sh
	$(PY) -m pytest -m cluster

demo: setup
	$(VENV)/bin/predictor run examples/demo_elbow.toml --out out/demo --replace
	@echo "demo report: out/demo/report.png (summary: out/demo/summary.json)"

bench: setup
	$(PY) -m workflows.bench --out bench/results --docs docs $(BENCH)

validate: setup
	$(PY) -m workflows.validate --out docs --bench bench/results

# Calibrate the feed velocity ratio and the line pressure fraction on the 12 published pressure
# drops (the solids friction stays the published Konno-Saito one, solids_friction_factor = 1 in the
# material: see the rig's README, "Solids friction"), then the gangue strength on the 12
# breakage rates (8000 particles per scheme), with leave-one-out cross-validation (about 25-40 min),
# and what the breakage rates identify of the strength (workflows/identifiability.py, about 1 min);
# the calibrated material and rig files replace data/materials/gangue.toml and
# data/validation/gangue_elbow/rig.toml (git shows the change). Fixed starting values (--start)
# make a repeated run give the same result. The run writes to out/calibration (an output never lies
# inside an input's folder) and its folder is then copied to data/validation/gangue_elbow/calibration.
CAL_OUT := out/calibration
CAL_DIR := data/validation/gangue_elbow/calibration
calibrate: setup
	$(VENV)/bin/predictor calibrate gangue_elbow data/validation/gangue_elbow/schemes.csv \
	  --material data/materials/gangue.toml --machine-functions data/machine_functions/$(RIG).json \
	  --params strength_F50_N,strength_shape,strength_size_exponent \
	  --pressure-drop-params feed_velocity_ratio,line_gauge_fraction_of_pa \
	  --start strength_F50_N=1.45e4,strength_shape=0.47,strength_size_exponent=1.25 --particles 8000 --loo \
	  --out $(CAL_OUT) --replace
	rm -rf $(CAL_DIR) && cp -r $(CAL_OUT) $(CAL_DIR)
	cp $(CAL_DIR)/material_calibrated.toml data/materials/gangue.toml
	cp $(CAL_DIR)/rig_calibrated.toml data/validation/gangue_elbow/rig.toml
	$(VENV)/bin/python -m workflows.identifiability

RIG ?= gangue_elbow
CORES ?= 2
# LAYOUTS="a.toml b.toml": a sweep derived from those lines (workflows/derive.py), written to WORK
# (default work/derived), with the settings of the RIG config; DRY=1 prints the cases and their cost
# SWEEP=file.yaml: that sweep configuration (docs/formats.md section 10) instead of a RIG's, its cases
# and fit in WORK (default work/<file stem>, fit WORK/machine_functions.json); not with LAYOUTS, nor with
# a RIG given on the command line (the Snakefile refuses both: sweep= takes no rig= or layouts=)
LAYOUTS ?=
WORK ?=
SWEEP ?=
# rig= unless SWEEP is given and RIG is only this file's default
RIG_CONFIG = $(if $(and $(SWEEP),$(filter file,$(origin RIG))),,rig=$(RIG))
machine-functions: setup
	$(VENV)/bin/snakemake -s workflows/Snakefile --cores $(CORES) --keep-going $(if $(DRY),-n) \
	  --config $(RIG_CONFIG) $(if $(LAYOUTS),layouts="$(LAYOUTS)") $(if $(SWEEP),sweep=$(SWEEP)) $(if $(WORK),work=$(WORK))

clean:
	rm -rf out $(EXT_BUILD) .pytest_cache
