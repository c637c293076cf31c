# ontime: the two commands are `make demo` and `make test`; each sets up what it needs.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
CHROMIUM := /usr/bin/chromium
PROMETHEUS := /usr/bin/prometheus
MOSQUITTO := /usr/sbin/mosquitto
PG_INITDB := $(firstword $(wildcard /usr/lib/postgresql/*/bin/initdb))
VDA_PEER := tests/vda5050

.PHONY: demo demo-vda test test-postgresql fuzz contract lint bench browser prometheus vda5050 postgresql clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,postgresql,ray]'
	@touch $@

venv: $(STAMP)

# The browser tests drive Debian's chromium; a missing browser is an error, never a skip.
browser:
	@if [ ! -x $(CHROMIUM) ]; then \
	  if [ "$$(id -u)" = "0" ] && [ -f /etc/debian_version ]; then \
	    echo "installing Debian's chromium for the browser tests"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	  else \
	    echo "The browser tests need Debian's chromium at $(CHROMIUM): run 'sudo apt-get install chromium'." >&2; \
	    exit 1; \
	  fi; \
	fi

# The Grafana dashboard's test queries Debian's Prometheus scraping the demo; like the
# browser, a Prometheus that cannot be installed is an error under `make test`. (On a host
# run by systemd, Debian's package also starts its own prometheus.service on :9090; the
# test runs one of its own on a free loopback port.)
prometheus:
	@if [ ! -x $(PROMETHEUS) ]; then \
	  if [ "$$(id -u)" = "0" ] && [ -f /etc/debian_version ]; then \
	    echo "installing Debian's prometheus for the Grafana dashboard's test"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends prometheus; \
	  else \
	    echo "The Grafana dashboard's test needs Debian's prometheus at $(PROMETHEUS): run 'sudo apt-get install --no-install-recommends prometheus'." >&2; \
	    exit 1; \
	  fi; \
	fi

# The VDA 5050 tests run ontime against vehicles it did not write (the npm package
# vda-5050-lib, pinned with the official JSON schemas in tests/vda5050/package-lock.json)
# through Debian's mosquitto. Like the browser, a missing broker or node is an error.
vda5050:
	@if [ ! -x $(MOSQUITTO) ]; then \
	  if [ "$$(id -u)" = "0" ] && [ -f /etc/debian_version ]; then \
	    echo "installing Debian's mosquitto for the VDA 5050 tests"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mosquitto; \
	  else \
	    echo "The VDA 5050 tests need Debian's mosquitto at $(MOSQUITTO): run 'sudo apt-get install --no-install-recommends mosquitto'." >&2; \
	    exit 1; \
	  fi; \
	fi
	@if ! command -v npm >/dev/null; then \
	  if [ "$$(id -u)" = "0" ] && [ -f /etc/debian_version ]; then \
	    echo "installing Debian's node and npm for the VDA 5050 tests"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends nodejs npm; \
	  else \
	    echo "The VDA 5050 tests need node and npm (node 18 or later): run 'sudo apt-get install nodejs npm'." >&2; \
	    exit 1; \
	  fi; \
	fi
	@if [ ! -d $(VDA_PEER)/node_modules ] || [ $(VDA_PEER)/package-lock.json -nt $(VDA_PEER)/node_modules ]; then \
	  npm ci --prefix $(VDA_PEER) --no-audit --no-fund --loglevel=error && touch $(VDA_PEER)/node_modules; \
	fi

# The history's tests on PostgreSQL start Debian's server themselves (initdb in a temporary
# folder, a free loopback port); like the browser, a server that cannot be installed is an
# error under `make test`.
postgresql:
	@if [ -z "$(PG_INITDB)" ] && ! command -v initdb >/dev/null; then \
	  if [ "$$(id -u)" = "0" ] && [ -f /etc/debian_version ]; then \
	    echo "installing Debian's postgresql for the history's tests on PostgreSQL"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends postgresql; \
	  else \
	    echo "The history's tests on PostgreSQL need Debian's postgresql: run 'sudo apt-get install --no-install-recommends postgresql'." >&2; \
	    exit 1; \
	  fi; \
	fi

demo: $(STAMP)
	$(BIN)/ontime serve --demo

# the demo's robots beside three VDA 5050 vehicles (mosquitto and vda-5050-lib's virtual ones)
demo-vda: $(STAMP) vda5050
	$(BIN)/python -m cli.demo_vda

# every test: the others in parallel on every core (pytest-xdist, a module's tests on one
# worker; TEST_JOBS=0 for none), then those marked `alone` one at a time, the machine theirs
TEST_JOBS ?= auto
test: $(STAMP) browser prometheus vda5050 postgresql
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadscope -m "not alone" --durations=30
	$(BIN)/python -m pytest -m alone --durations=10

# the service's tests again, each history in a PostgreSQL database of its own (`pytest --db
# postgresql` puts every InProcessService and make_server there): the modules that pass on
# it, restart and retention among them (docs/scale-out.md names those that do not yet)
PG_TESTS ?= tests/service/test_postgres.py tests/service/test_api.py \
	tests/service/test_schedule.py tests/service/test_fleet.py tests/service/test_decimate.py \
	tests/service/test_stuck.py tests/service/test_webhook_delivery.py \
	tests/service/test_webhook_sender.py tests/service/test_webhooks.py \
	tests/service/test_requeue.py tests/service/test_door.py tests/service/test_metrics.py \
	tests/service/test_pool.py tests/service/test_readiness.py tests/service/test_logs.py \
	tests/service/test_relay.py tests/service/test_stepping.py \
	tests/service/test_forecastpool.py tests/service/test_alerts.py \
	tests/service/test_causes.py tests/service/test_deliveries.py \
	tests/service/test_details.py tests/service/test_zonehistory_world.py
test-postgresql: $(STAMP) postgresql
	$(BIN)/python -m pytest --db postgresql $(PG_TESTS)

# The stateful fuzz of the API with a longer budget than `make test` gives it.
FUZZ_STEPS ?= 3000
fuzz: $(STAMP)
	ONTIME_FUZZ_STEPS=$(FUZZ_STEPS) $(BIN)/python -m pytest tests/service/test_fuzz_stateful.py -s
	ONTIME_EXPLORE=1 $(BIN)/python -m pytest tests/sim/test_navigator_cases.py
	ONTIME_FLEET_EXAMPLES=10 ONTIME_FLEET_MAX_ROBOTS=30 ONTIME_STREAM_EXAMPLES=10 \
		$(BIN)/python -m pytest tests/sim/test_fleets_generated.py

# schemathesis with all its checks against `ontime serve`, without a token and with one, with a
# larger budget than `make test` gives it (cases per operation and phase; the seed picks them).
CONTRACT_EXAMPLES ?= 1000
CONTRACT_SEED ?= 1
contract: $(STAMP)
	ONTIME_CONTRACT_EXAMPLES=$(CONTRACT_EXAMPLES) ONTIME_CONTRACT_SEED=$(CONTRACT_SEED) \
		$(BIN)/python -m pytest tests/service/test_contract.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/ontime bench

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
