# The README's two commands. Both create .venv if missing and install the project into it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
REPORT_DIR ?= reports/demo

.PHONY: demo test bench setup clean readme-demo suite wrong-maps calibration closed-loop

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/navsvc replay data/seneca --map data/seneca/ortho_0p30m.tif --localizer ncc --report $(REPORT_DIR)/ncc
	$(VENV)/bin/navsvc replay data/seneca --map data/seneca/ortho_0p30m.tif --localizer sift --report $(REPORT_DIR)/sift

SHARED_FLIGHTS ?= ../shared/data/flights
SUITE_DIR ?= reports/suite

# every flight of data/seneca and, when that folder exists, $(SHARED_FLIGHTS), with ncc; one table + suite.json
suite: $(STAMP)
	$(VENV)/bin/navsvc replay --suite data/seneca $(if $(wildcard $(SHARED_FLIGHTS)),--suite $(SHARED_FLIGHTS)) \
		--localizer ncc --report $(SUITE_DIR)

SHARED_MAPS ?= ../shared/data/orthophotos
WRONG_MAPS_DIR ?= reports/wrong_maps

# the same flights over every other map on their grid, their map shifted and mirrored: no fix_type 3 may be sent
wrong-maps: $(STAMP)
	$(VENV)/bin/navsvc replay --suite data/seneca $(if $(wildcard $(SHARED_FLIGHTS)),--suite $(SHARED_FLIGHTS)) \
		$(if $(wildcard $(SHARED_MAPS)),--wrong-maps $(SHARED_MAPS),--wrong-maps data/seneca) \
		--localizer ncc --report $(WRONG_MAPS_DIR) --no-plots

# fit ncc's sigma and the track-integrity model on Seneca + rendered training-map flights, check on the rest
calibration: $(STAMP)
	$(PY) -m sim.calibration --calibrate data/seneca $(if $(wildcard $(SHARED_MAPS)),--calibrate synthetic:$(SHARED_MAPS)/train) \
		$(if $(wildcard $(SHARED_FLIGHTS)),--check $(SHARED_FLIGHTS)) $(if $(wildcard $(SHARED_MAPS)),--check synthetic:$(SHARED_MAPS)/val) \
		--json reports/calibration.json

DENSE_JSON ?= docs/dense_flights.json
DENSE_ONLY ?=

# dense closed-loop flights (issue 21): every map x 2 and 5 Hz x lawn-mower and transit, 10 min each, all stacks;
# DENSE_ONLY="--only 'swiss_*-transit-2hz'" flies a subset; the results are kept in docs/dense_flights.json (committed,
# so a later session on another machine resumes the matrix where this one stopped) and the table in docs/autopilots.md
closed-loop: $(STAMP)
	$(PY) -m sim.dense_flights data/seneca/ortho_0p30m.tif $(if $(wildcard $(SHARED_MAPS)),$(SHARED_MAPS)/train $(SHARED_MAPS)/val) \
		--json $(DENSE_JSON) --resume --page docs/autopilots.md $(DENSE_ONLY)

readme-demo: $(STAMP)
	$(PY) -m sim.readme_table README.md $(REPORT_DIR)/ncc/report.json $(REPORT_DIR)/sift/report.json

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m sim.bench --out bench.json --page docs/performance.md

clean:
	rm -rf $(VENV) reports build *.egg-info
