# flexbeam: `make demo` runs the main job, `make test` runs every test. Both set up .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.stamp-install
SOURCES := pyproject.toml $(shell find src runtime -type f \( -name '*.py' -o -name '*.c' -o -name '*.h' -o -name 'CMakeLists.txt' -o -path 'runtime/export/*' \) 2>/dev/null)

.PHONY: demo test test-c test-py bench vectors clean clang chromium rt-demo native-daqp wheel-daqp \
	daqp-native-build

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(SOURCES) | $(PY)
	$(PY) -m pip install --quiet ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	mkdir -p results
	$(VENV)/bin/flexbeam model configs/hiwin.toml --modes 3 --plot results/mode_shapes.png
	$(VENV)/bin/flexbeam design configs/hiwin.toml | tee results/design.txt
	-$(VENV)/bin/flexbeam design configs/hiwin-paper.toml > results/design-paper.txt
	$(VENV)/bin/flexbeam plan configs/hiwin.toml --target 0.4 --plot results/plan.png
	$(VENV)/bin/flexbeam plan configs/hiwin.toml --target 0.4 --json > results/plan.json
	$(VENV)/bin/flexbeam compare configs/hiwin.toml --out results/compare
	-$(VENV)/bin/flexbeam design configs/hiwin-switching.toml > results/design-switching.txt
	$(VENV)/bin/flexbeam compare configs/hiwin-switching.toml --out results/compare-switching
	@echo "wrote results/: mode_shapes.png, design.txt, design-paper.txt, plan.png, plan.json,"
	@echo "      compare/report.html with the table and figures 5, 6, 7, 10, and the same for"
	@echo "      the paper's switching law of configs/hiwin-switching.toml (design-switching.txt,"
	@echo "      compare-switching/)"

test-c: $(STAMP)
	$(VENV)/bin/cmake -S runtime -B build/runtime-tests -DFLEXBEAM_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug >/dev/null
	$(VENV)/bin/cmake --build build/runtime-tests -j2 >/dev/null
	$(VENV)/bin/ctest --test-dir build/runtime-tests --output-on-failure

# the export test compiles with gcc and clang: install clang when the system lacks it
clang:
	@command -v clang >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && \
		(apt-get update -qq && apt-get install -y -qq clang) >/dev/null 2>&1; } || \
		echo "make: clang could not be installed; tests/test_export.py's clang build will say so"

# tests/test_report_browser.py loads the comparison report in headless Chromium: install it
# (Debian's chromium; its driver too, for other tools) when the system lacks it
chromium:
	@command -v chromium >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
		chromium chromium-driver) >/dev/null 2>&1; } || \
		echo "make: chromium could not be installed; tests/test_report_browser.py will say so"

# DAQP built from its source for this CPU (-O3 -march=native, or DAQP_CFLAGS=...; its wheel
# is generic x86-64): a long-horizon solve of a mid-move replan about 2.5x faster, plans
# within about 1e-12 V of the wheel's but not its bits (docs/paper-notes.md N47, session 19).
# `make native-daqp` installs such a build in .venv; `make wheel-daqp` puts the wheel back.
# The build below (daqp-native-build) sits beside the installed one, for the tests and the
# bench that compare the two.
DAQP_VERSION = $(shell $(PY) -c "import flexbeam.cache as c; print(c.distribution_version('daqp'))")
DAQP_NATIVE := build/daqp-native
DAQP_CFLAGS ?= -O3 -march=native

# remade when the installed version, the flags or the CPU differ from the stamp's; without a
# network or a compiler it says so, and tests/test_daqp_builds.py fails with that message
daqp-native-build: | $(STAMP)
	@want="$(DAQP_VERSION) $(DAQP_CFLAGS) $$(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2)"; \
	if [ "$$(cat $(DAQP_NATIVE)/.stamp 2>/dev/null)" != "$$want" ]; then \
		echo "make: DAQP $(DAQP_VERSION) from its source with $(DAQP_CFLAGS) into $(DAQP_NATIVE)"; \
		rm -rf $(DAQP_NATIVE) && mkdir -p $(DAQP_NATIVE) && \
		CFLAGS="$(DAQP_CFLAGS)" $(PY) -m pip install --quiet --no-cache-dir --no-deps \
			--no-binary daqp --target $(DAQP_NATIVE) "daqp==$(DAQP_VERSION)" && \
		echo "$$want" > $(DAQP_NATIVE)/.stamp || \
		echo "make: DAQP could not be built from its source; tests/test_daqp_builds.py will say so"; \
	fi

native-daqp: $(STAMP)
	CFLAGS="$(DAQP_CFLAGS)" $(PY) -m pip install --quiet --no-cache-dir --no-deps --force-reinstall \
		--no-binary daqp "daqp==$(DAQP_VERSION)"

wheel-daqp: $(STAMP)
	$(PY) -m pip install --quiet --no-deps --force-reinstall --only-binary daqp \
		"daqp==$(DAQP_VERSION)"

test-py: $(STAMP) clang chromium daqp-native-build
	$(PY) -m pytest -n auto --durations=15

test: test-c test-py

vectors: $(STAMP)
	$(PY) -m flexbeam.testvectors runtime/tests/vectors

# the exported controller in real time (flexbeam-rt): 10 s of the demo move, latency table
rt-demo: $(STAMP)
	mkdir -p build
	$(VENV)/bin/flexbeam explicit build configs/hiwin.toml --samples 0 --moves 0 \
		--moves-between 0,0.4 --out build/rt-demo-law.npz
	$(VENV)/bin/flexbeam export configs/hiwin.toml --law build/rt-demo-law.npz --out build/rt-demo --force
	$(MAKE) -C build/rt-demo rt-demo

bench: $(STAMP) daqp-native-build
	$(PY) bench/run.py

clean:
	rm -rf build results $(STAMP)
