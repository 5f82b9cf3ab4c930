# coefpack — every command a user needs. Only Python 3.11+ and make are assumed:
# the first target that needs Python creates .venv from the committed lock files.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
COEFPACK := $(VENV)/bin/coefpack
STAMP := $(VENV)/.installed

CAMPAIGNS := $(patsubst raw_data/%/campaign.toml,%,$(wildcard raw_data/*/campaign.toml))
SOURCES := $(shell find coefpack pipeline panel synthetic -name '*.py' -o -name '*.json' 2>/dev/null) pyproject.toml requirements.lock
# Ground truth of synthetic campaigns is for the tests; the build never reads it.
raw_files = $(shell find raw_data/$(1) -type f -not -path '*/truth/*')

.PHONY: fits test bench report release clean distclean lock venv help
.DEFAULT_GOAL := help

help:
	@echo "make fits     build every campaign under raw_data/ into fits/<campaign>/"
	@echo "make test     run the test suite"
	@echo "make bench    run the benchmarks, write bench/results/<machine>.json and .md"
	@echo "               [BEFORE=old-checkout-with-.venv] [QUICK=1]"
	@echo "make report   QA report of every build (fits/reports/<campaign>/report.html, qa.json)"
	@echo "make release CAMPAIGN=name VERSION=X.Y.Z   release a verified build and commit it"
	@echo "make clean    remove builds and caches (never releases)"

venv: $(STAMP)
$(STAMP): requirements.lock requirements-dev.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --require-hashes -r requirements-dev.lock
	@# [all] = the locks above (tests/test_distribution.py checks that every extra is pinned there)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e '.[all]'
	@touch $@

define campaign_rule
fits/$(1)/manifest.json: $$(call raw_files,$(1)) $$(SOURCES) | $$(STAMP)
	$$(COEFPACK) build raw_data/$(1) --out fits/$(1)
endef
$(foreach c,$(CAMPAIGNS),$(eval $(call campaign_rule,$(c))))

fits: $(foreach c,$(CAMPAIGNS),fits/$(c)/manifest.json)

test: $(STAMP)
	@tools/need-chromium
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check --require-hashes -r requirements-bench.lock
	$(PY) bench/run.py $(if $(BEFORE),--before $(BEFORE)) $(if $(QUICK),--quick)

report: fits
	@for c in $(CAMPAIGNS); do $(COEFPACK) report fits/$$c || exit 1; done

release: $(STAMP)
	@test -n "$(CAMPAIGN)" -a -n "$(VERSION)" || { echo "usage: make release CAMPAIGN=name VERSION=X.Y.Z"; exit 2; }
	$(MAKE) fits/$(CAMPAIGN)/manifest.json
	$(COEFPACK) release fits/$(CAMPAIGN) --version $(VERSION)
	git add fits/releases/$(CAMPAIGN)/$(VERSION)
	git commit -m "Release $(CAMPAIGN) $(VERSION)" -- fits/releases/$(CAMPAIGN)/$(VERSION)

clean:
	rm -rf $(foreach c,$(CAMPAIGNS),fits/$(c)) fits/.cache fits/.*.new-* fits/.*.old-* fits/.*.lock

distclean: clean
	rm -rf $(VENV)

lock: $(STAMP)
	$(PY) tools/lock.py

# Fault injection (issue 16). `make fuzz`: a long random hypothesis run of the ingest fuzzing
# (FUZZ_EXAMPLES per property; `make test` runs a few derandomized ones). `make faults`: kill,
# race and disk-full cases (RLIMIT_FSIZE, no privileges), skipped by `make test`.
FUZZ_EXAMPLES ?= 500
.PHONY: fuzz faults
fuzz: $(STAMP)
	COEFPACK_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -p no:warnings tests/test_faults_fuzz.py

faults: $(STAMP)
	COEFPACK_FAULTS=1 $(PY) -m pytest -q tests/test_faults_os.py
