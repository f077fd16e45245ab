# Two front-door commands: `make run` (the main job) and `make test` (lint + tests).
# Both create .venv on first use; later calls install nothing.
PY      := .venv/bin/python
STAMP   := .venv/.installed

.PHONY: venv test run lint clean

venv: $(STAMP)

# torch first, from the CPU wheel on disk: any other torch requirement would pull a CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[rl,dev,ray,stats,tune,contrib]"
	touch $(STAMP)

lint: venv
	.venv/bin/ruff check .

# one pytest worker per core (pytest-xdist): the suite is CPU-bound and single-threaded
test: lint
	$(PY) -m pytest -n auto --durations=15

# the benchmark suite: PD against the shipped PPO, SAC and DAgger policies, every scenario (each
# agent in those of its control modes), 20 episodes each, on one worker per core
run: venv
	$(PY) scripts/benchmark.py --scenarios all --agents pd,ppo,sac,dagger --episodes 20

clean:
	rm -rf .venv runs .pytest_cache .ruff_cache
