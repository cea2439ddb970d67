# pkm: the README's two commands are `make demo` and `make test`; `make help` lists the rest.
# Every target sets up what it needs first (scripts/bootstrap.sh, idempotent).
SHELL := /bin/bash
.DEFAULT_GOAL := help
ENV := source scripts/env.sh &&
PYTEST_ARGS ?=

.PHONY: help setup demo test test-unit lint typecheck bench lock clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: ## create .venv, repair the wheels, colcon build into ros_ws/ (idempotent)
	@./scripts/bootstrap.sh

demo: setup ## bring up the simulated machine, run the demo part, record, summarise, plot
	@./pkm demo

test: setup ## run the whole test suite (unit and multi-process ROS tests)
	@$(ENV) python -m pytest tests $(PYTEST_ARGS)

test-unit: setup ## run the tests that need no ROS graph (not marked ros)
	@$(ENV) python -m pytest tests -m "not ros" $(PYTEST_ARGS)

lint: setup ## ruff and mypy (strict on the ROS-free core)
	@$(ENV) ruff check src tests bench scripts && mypy

bench: setup ## run the benchmarks and print their results
	@$(ENV) for b in bench/bench_*.py; do echo "== $$b"; python $$b || exit 1; done

lock: ## re-pin requirements.lock from the current .venv
	@.venv/bin/pip freeze | grep -vE '^(rclpy|rcutils)==' > /tmp/pkm-freeze.txt && echo "review /tmp/pkm-freeze.txt"

clean: ## remove the colcon build (keeps .venv and bags)
	rm -rf ros_ws/build ros_ws/install ros_ws/log ros_ws/.pkm-build
