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
	$(PY) -m pip install --quiet -e ".[rl,dev,ray,stats,tune,contrib,onnx]"
	touch $(STAMP)

lint: venv
	.venv/bin/ruff check .

# one pytest worker per core (pytest-xdist): the suite is CPU-bound and single-threaded
test: lint
	$(PY) -m pytest -n auto --durations=15

# the comparison the benchmark reports, on fewer episodes: default and the scenarios with
# headroom (configs/benchmark/headroom.yaml), the tuned classical ladder's pick, its oracle-sensing
# upper bound, the dwell rule, and every shipped learned agent over all of its training seeds,
# 10 test episodes each (the README's figures: the same with --episodes 30)
run: venv
	$(PY) scripts/benchmark.py --scenarios headroom --split test --episodes 10 \
		--agents best_classical,upper_bound,dwell,ppo,sac,recurrent_ppo,dagger

clean:
	rm -rf .venv runs .pytest_cache .ruff_cache
