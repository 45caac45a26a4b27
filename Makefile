# Two commands for a fresh clone: `make demo` (the main job) and `make test`.
# Both create the virtual environment in .venv and install the project into it when needed
# (with the dev and ray extras: the tests start a local Ray cluster).
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo studio test test-slow test-cpu-variants bench lint typecheck clean protos protos-check serve

$(STAMP): pyproject.toml constraints.txt
	@PY=$$(./scripts/find-python) || exit 1; \
	  if [ ! -x $(BIN)/python ]; then echo "creating $(VENV) with $$PY"; "$$PY" -m venv $(VENV) || exit 1; fi
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev,ray]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ard demo --out out/demo

# The way in for a person: the designer's studio in the browser (prints its address).
studio: $(STAMP)
	$(BIN)/ard studio

# The studio's browser tests drive the system's Chromium (Debian's package; Playwright's own
# browser download cannot work offline). Installed when missing, as root, through apt.
CHROMIUM := /usr/bin/chromium
$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ]; then apt-get install -y --no-install-recommends chromium >/dev/null || \
	  { apt-get update >/dev/null && apt-get install -y --no-install-recommends chromium >/dev/null; }; \
	else echo "error: the studio's browser tests need Chromium at $(CHROMIUM): sudo apt-get install chromium"; exit 1; fi

NODE_STAMP := clients/node/node_modules/.installed
$(NODE_STAMP): clients/node/package.json clients/node/package-lock.json
	@command -v npm >/dev/null || { echo "error: the service tests run the Node.js client: install Node.js >= 18 and npm"; exit 1; }
	cd clients/node && npm ci --no-audit --no-fund --loglevel=error
	@touch $(NODE_STAMP)

# The studio page's vendored libraries (studio/static/vendor/, copied by scripts/vendor-studio):
# tests/studio/test_vendored.py compares them with what npm installs from the lock file.
STUDIO_NODE_STAMP := studio/frontend/node_modules/.installed
$(STUDIO_NODE_STAMP): studio/frontend/package.json studio/frontend/package-lock.json
	@command -v npm >/dev/null || { echo "error: the studio's vendoring test runs npm: install Node.js >= 18 and npm"; exit 1; }
	cd studio/frontend && npm ci --no-audit --no-fund --loglevel=error
	@touch $(STUDIO_NODE_STAMP)

# The type check first; then two workers, one test file each at a time (files share their compiled
# functions and servers), the longest files first (tests/conftest.py's LONGEST_FIRST, not xdist's
# order by number of tests).
# Most of the suite's time is XLA compiling many small programs, so it compiles them at XLA's
# optimisation level 0 (every process the tests start inherits the flag): half the compile time,
# the same computations, rounded as unoptimised code rounds (20 min of CPU -> 15.5 here). Not
# tests/test_nuts_defaults.py: its long NUTS runs are 4x slower unoptimised, and it counts divergent
# transitions, which depend on the rounding; it runs after, at the default level, as do the
# cross-machine tests (test-cpu-variants) and the installs' design loops in .ci/run.
FAST_COMPILE := --xla_backend_optimization_level=0
test: $(STAMP) $(NODE_STAMP) $(STUDIO_NODE_STAMP) $(CHROMIUM)
	./scripts/typecheck
	XLA_FLAGS="$(FAST_COMPILE) $$XLA_FLAGS" $(BIN)/python -m pytest -m "not slow" -q -n 2 --dist loadfile \
	  --no-loadscope-reorder --durations=25 --ignore=tests/test_nuts_defaults.py
	$(BIN)/python -m pytest -m "not slow" -q -n 2 --durations=5 tests/test_nuts_defaults.py

# The tests that compare with values computed elsewhere (pins from another machine, other processes,
# Ray workers, the JavaScript world and client) once more under two other CPU configurations: XLA
# limited to SSE4.2 (no AVX, no FMA: other reduction code), and one core (other thread partitions).
# Each run makes a fresh compilation cache, so no code compiled for one configuration is reused.
CROSS_MACHINE_TESTS := tests/test_highway_pinned.py \
	tests/test_executors.py::test_ray_executor_plans_what_the_local_executor_plans \
	tests/test_executors.py::test_ray_and_threads_plan_lavaland_exactly_alike \
	tests/test_lavaland.py::test_javascript_lavaland_has_the_same_cell_features \
	tests/test_nuts_defaults.py::test_the_stored_reference_is_the_posterior_of_the_stored_data \
	tests/test_nuts_defaults.py::test_the_default_nuts_run_is_within_a_tenth_of_a_reference_sd \
	tests/test_nuts_defaults.py::test_sequential_and_vectorized_chains_draw_the_same \
	tests/rpc/test_remote_world.py::test_the_javascript_world_gives_the_in_process_session_bit_for_bit \
	tests/rpc/test_security_and_clients.py::test_the_node_client_drives_a_design_loop
test-cpu-variants: $(STAMP) $(NODE_STAMP)
	XLA_FLAGS=--xla_cpu_max_isa=SSE4_2 $(BIN)/python -m pytest -m "not slow" -q -n 2 --dist loadfile $(CROSS_MACHINE_TESTS)
	taskset -c 0 $(BIN)/python -m pytest -m "not slow" -q -p no:xdist $(CROSS_MACHINE_TESTS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow -q

bench: $(STAMP)
	$(BIN)/python -m benchmarks.bench_planner --json

lint: $(STAMP)
	$(BIN)/ruff check .

# mypy: strict on ard_pp, and on ard_pp_service (service/) but for its generated code (pyproject.toml).
typecheck: $(STAMP)
	./scripts/typecheck

serve: $(STAMP)
	$(BIN)/ard serve

clean:
	rm -rf $(VENV) out .pytest_cache clients/node/node_modules studio/frontend/node_modules

# Generated gRPC code: `make protos` regenerates it; `make protos-check` fails when it is stale.
protos: $(STAMP)
	./scripts/gen-protos service/ard/v1

protos-check: $(STAMP)
	@tmp=$$(mktemp -d); ./scripts/gen-protos $$tmp && \
	  for f in $$(ls $$tmp); do \
	    cmp -s $$tmp/$$f service/ard/v1/$$f || { echo "service/ard/v1/$$f is stale: run 'make protos'"; rm -rf $$tmp; exit 1; }; \
	  done; rm -rf $$tmp; echo "generated code is up to date"
