# mhev-hil: every target creates .venv if missing and installs the project into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow test-vcan bench report clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,report]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hil demo

# -n auto: one pytest-xdist worker per CPU (tests share no files, ports or virtual channels)
test: $(STAMP)
	$(PY) -m pytest -q -n auto -m "not vcan and not slow"

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# SocketCAN tier: plant and ECU as two processes on a real vcan0, checked by can-utils; runs
# directly where this kernel has vcan0, else in a qemu VM (see tools/vcan/run-tier.sh)
test-vcan: $(STAMP)
	tools/vcan/run-tier.sh $(PY)

bench: $(STAMP)
	$(PY) benchmarks/bench_plant.py
	$(PY) benchmarks/bench_realtime.py

# the paper's cases for both powertrains -> report/report.md (several minutes); the two
# figures the README shows are copied from this run, never edited by hand
report: $(STAMP)
	$(VENV)/bin/hil report --out report
	mkdir -p docs/figures
	cp report/figures/fig5-accel-0-100.png report/figures/fig6-upshifts-2-5.png docs/figures/

clean:
	rm -rf $(VENV) build *.egg-info
