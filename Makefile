# Two commands for a fresh clone: `make demo` (the main job) and `make test`.
# Both create the virtual environment in .venv and install the project into it when needed
# (with the dev and ray extras: the tests start a local Ray cluster).
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench lint typecheck clean protos protos-check serve

$(STAMP): pyproject.toml constraints.txt
	@PY=$$(./scripts/find-python) || exit 1; \
	  if [ ! -x $(BIN)/python ]; then echo "creating $(VENV) with $$PY"; "$$PY" -m venv $(VENV) || exit 1; fi
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev,ray]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ard demo --out out/demo

NODE_STAMP := clients/node/node_modules/.installed
$(NODE_STAMP): clients/node/package.json clients/node/package-lock.json
	@command -v npm >/dev/null || { echo "error: the service tests run the Node.js client: install Node.js >= 18 and npm"; exit 1; }
	cd clients/node && npm ci --no-audit --no-fund --loglevel=error
	@touch $(NODE_STAMP)

# The type check first; then two workers, one test file each at a time (files share their compiled
# functions and servers).
test: $(STAMP) $(NODE_STAMP)
	./scripts/typecheck
	$(BIN)/python -m pytest -m "not slow" -q -n 2 --dist loadfile

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_planner.py --json

lint: $(STAMP)
	$(BIN)/ruff check .

# mypy: strict on ard_pp, and on ard_pp_service (service/) but for its generated code (pyproject.toml).
typecheck: $(STAMP)
	./scripts/typecheck

serve: $(STAMP)
	$(BIN)/ard serve

clean:
	rm -rf $(VENV) out .pytest_cache clients/node/node_modules

# Generated gRPC code: `make protos` regenerates it; `make protos-check` fails when it is stale.
protos: $(STAMP)
	./scripts/gen-protos service/ard/v1

protos-check: $(STAMP)
	@tmp=$$(mktemp -d); ./scripts/gen-protos $$tmp && \
	  for f in $$(ls $$tmp); do \
	    cmp -s $$tmp/$$f service/ard/v1/$$f || { echo "service/ard/v1/$$f is stale: run 'make protos'"; rm -rf $$tmp; exit 1; }; \
	  done; rm -rf $$tmp; echo "generated code is up to date"
