# hexagen: `make generate` renders the C for AIRFRAME into OUT; `make test` runs every check.
# The first use creates .venv and installs the project into it.

PYTHON   ?= python3
VENV     := .venv
PY       := $(VENV)/bin/python
HEXAGEN  := $(VENV)/bin/hexagen
AIRFRAME ?= model/airframes/s550.toml
OUT      ?= generated
SCENARIO ?= paper-circle
CAMPAIGN ?= circle-gusts
RUNS     ?= 1000
SEED     ?= 1
# make test's workers (pytest-xdist): every core; the PX4 tests share one (tests/conftest.py)
JOBS     ?= auto

.PHONY: all generate design test verify fly bench mutation campaign study px4-sitl px4-wind px4-failsafe clean

all: generate

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -c constraints.txt -e '.[test,plot]'
	touch $@

generate: $(VENV)/.installed
	$(HEXAGEN) generate --airframe $(AIRFRAME) --out $(OUT)

design: $(VENV)/.installed
	$(HEXAGEN) design --airframe $(AIRFRAME)

test: $(VENV)/.installed
	$(PY) -m pytest -n $(JOBS) --dist loadgroup

verify: $(VENV)/.installed
	$(HEXAGEN) verify

fly: $(VENV)/.installed
	$(HEXAGEN) fly --airframe $(AIRFRAME) --scenario $(SCENARIO)

bench: $(VENV)/.installed
	$(HEXAGEN) bench

# hexagen's module flown in PX4's SIH next to PX4's own controllers (needs a PX4 tree), one boot
# recorded as docs/px4-sitl-s550-tuned-boot-$(BOOT).json (docs/px4.md's table: `hexagen px4 boots`).
BOOT ?= 1
px4-sitl: $(VENV)/.installed
	$(HEXAGEN) px4 sitl --tree "$(HEXAGEN_PX4_DIR)" --airframe s550-tuned --record docs/px4-sitl-s550-tuned-boot-$(BOOT).json

# The paper's case in SIH: after px4-sitl's flights, its 5.9 m/s wind toward WIND deg (counter-clockwise
# from east) with gusts of seed SEED, hexagen and PX4's stock cascade on its circle; one boot recorded as
# docs/px4-sitl-s550-tuned-wind-$(BOOT).json (docs/px4.md's table: `hexagen px4 winds`)
WIND ?= 30
px4-wind: $(VENV)/.installed
	$(HEXAGEN) px4 sitl --tree "$(HEXAGEN_PX4_DIR)" --airframe s550-tuned --wind $(WIND) --wind-seed $(SEED) \
		--wind-record docs/px4-sitl-s550-tuned-wind-$(BOOT).json

# The module's failure paths flown in SIH (stale attitude, lost position, arming, stop, hand-overs, MAVSDK)
px4-failsafe: $(VENV)/.installed
	$(HEXAGEN) px4 failsafe --tree "$(HEXAGEN_PX4_DIR)" --airframe s550-tuned

# A Monte-Carlo campaign on a local Dask cluster (rerun to resume): `make campaign RUNS=10000`
campaign: $(VENV)/.installed
	$(HEXAGEN) campaign $(CAMPAIGN) --runs $(RUNS) --seed $(SEED) --out build/campaign-$(CAMPAIGN)-seed$(SEED)

# The README's gamma study
study: $(VENV)/.installed
	$(HEXAGEN) study gamma-study --gamma z --points 5 --runs 4 --seed 1 --out build/study

# MUTATION_FLAGS: e.g. --suite-junit build/suite.xml (CI: the suite it just ran stands as the baseline)
mutation: $(VENV)/.installed
	$(HEXAGEN) mutation $(MUTATION_FLAGS)

clean:
	rm -rf $(VENV) build .pytest_cache
