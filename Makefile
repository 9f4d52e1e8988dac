# Quick start (README): `make demo` and `make test`. Both bootstrap .venv, the CMake fix and the
# colcon build on first use (tools/bootstrap.sh; a no-op when current).
SHELL := /bin/bash
ENV := set -eo pipefail; . ./env.sh
PYTEST_ARGS ?=

.PHONY: bootstrap demo test test-python test-firmware bench clean

bootstrap:
	@tools/bootstrap.sh

# The main job on the embedded default: the ROS graph plays the bundled 24-h cold-chain trace on
# the simulated chamber as fast as it can go (86,401 samples: about 2 min on an idle 2-core
# machine at ~800 samples/s, more on a loaded one; the progress line gives the ETA), metrics in
# out/demo/.
demo: bootstrap
	@mkdir -p out/demo
	@$(ENV); export ROS_AUTOMATIC_DISCOVERY_RANGE=$${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}; \
	  echo "demo: peltier-chamber run (ROS 2 graph, simulated chamber, bundled 24-h trace)"; \
	  peltier-chamber run --metrics-json out/demo/metrics.json; \
	  echo "demo: metrics written to out/demo/metrics.json"

# pytest exit 5 ("no tests collected") is a failure here, like any other non-zero status.
test: bootstrap test-firmware test-python

test-python: bootstrap
	@$(ENV); python -m pytest -q --durations=20 $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; fi; exit $$rc

# the firmware's host tests and the compile check of its ESP-IDF glue (skipped, saying so, when
# the ESP-IDF headers are absent)
test-firmware:
	@if [ -f firmware/Makefile ]; then \
	  py=$(CURDIR)/.venv/bin/python; [ -x "$$py" ] || py=python3; \
	  $(MAKE) --no-print-directory -C firmware test idf-check PYTHON="$$py"; fi

bench: bootstrap
	@$(ENV); for b in bench/bench_*.py; do echo "== $$b"; python "$$b"; done

clean:
	rm -rf build install log .venv
