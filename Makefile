# One-command workflows on a fresh Debian machine: `make demo` (the main job) and `make test`.
# Every step is idempotent: Debian packages only when missing, one virtual environment in .venv,
# an incremental rebuild of the C++ extension (persistent build dir, no build isolation).

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DEBS   := g++ cmake ninja-build python3-venv libeigen3-dev libpcl-dev libbenchmark-dev
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# PCL's optional VTK/OpenNI lookups fail without MPI for C and are not needed (same as pyproject.toml).
PCL_QUIET := -DCMAKE_DISABLE_FIND_PACKAGE_VTK=ON -DCMAKE_DISABLE_FIND_PACKAGE_OpenNI=ON \
	-DCMAKE_DISABLE_FIND_PACKAGE_OpenNI2=ON -DCMAKE_DISABLE_FIND_PACKAGE_libusb=ON
# torch pinned to the CPU build that pip finds locally; a loose spec would pull a multi-GB CUDA build.
TORCH  ?= torch==2.13.0

.PHONY: demo test test-asan fuzz deps venv install bench-cpp clean

demo: install
	$(BIN)/mojito demo

test: install
	$(BIN)/python -m pytest -q tests

deps:
	@missing=$$(for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages: $$missing"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi

$(BIN)/python: | deps
	$(PYTHON) -m venv $(VENV)

venv: $(BIN)/python
	@$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install -q "$(TORCH)"
	@$(BIN)/python -c "import scikit_build_core, pybind11" 2>/dev/null || \
	  $(BIN)/pip install -q "scikit-build-core>=0.10" "pybind11>=2.12"

install: venv
	$(BIN)/pip install -q --no-build-isolation ".[test]"

# The extension built with AddressSanitizer and UBSan (-O1 -g, in its own build folder), copied with the
# package's Python files into build/asan/pkg, which goes first on PYTHONPATH (checked: the imported _core is
# that one, and it links libasan); then the LiDAR, PCD and scoring tests and every fuzz corpus run against
# it, with the sanitizer runtimes preloaded into the venv's Python. The object rule appends -O1 after the
# targets' own -O3. GCC leaves float-cast-overflow out of -fsanitize=undefined: it is named here.
ASAN_DIR   := build/asan
ASAN_SAN   := address,undefined,float-cast-overflow
ASAN_TESTS ?= tests/lidar tests/scoring tests/cli/test_cli_tokenize.py tests/test_safe_pickle.py tests/test_fuzz.py
ASAN_ENV    = LD_PRELOAD="$$(g++ -print-file-name=libasan.so) $$(g++ -print-file-name=libubsan.so)" \
	ASAN_OPTIONS=detect_leaks=0:max_allocation_size_mb=3072 UBSAN_OPTIONS=print_stacktrace=1 \
	PYTHONPATH=$(abspath $(ASAN_DIR)/pkg)

test-asan: install
	cmake -S . -B $(ASAN_DIR) -G Ninja -DCMAKE_BUILD_TYPE=Debug $(PCL_QUIET) \
	  -DPython_EXECUTABLE=$(abspath $(BIN)/python) -Dpybind11_DIR="$$($(BIN)/python -m pybind11 --cmakedir)" \
	  -DCMAKE_CXX_FLAGS="-fsanitize=$(ASAN_SAN) -fno-sanitize-recover=$(ASAN_SAN) -fno-omit-frame-pointer -g" \
	  -DCMAKE_MODULE_LINKER_FLAGS="-fsanitize=$(ASAN_SAN)" \
	  "-DCMAKE_CXX_COMPILE_OBJECT=<CMAKE_CXX_COMPILER> <DEFINES> <INCLUDES> <FLAGS> -O1 -o <OBJECT> -c <SOURCE>"
	cmake --build $(ASAN_DIR) -j2 --target _core
	rm -rf $(ASAN_DIR)/pkg && mkdir -p $(ASAN_DIR)/pkg && cp -r python/mojito $(ASAN_DIR)/pkg/
	rm -f $(ASAN_DIR)/pkg/mojito/_core*.so && cp $(ASAN_DIR)/_core*.so $(ASAN_DIR)/pkg/mojito/
	readelf -d $(ASAN_DIR)/pkg/mojito/_core*.so | grep -q 'NEEDED.*libasan' || { echo "_core is not sanitized"; exit 1; }
	$(ASAN_ENV) $(BIN)/python -c "import pathlib, mojito._core as c; \
	  assert pathlib.Path(c.__file__).parent == pathlib.Path('$(abspath $(ASAN_DIR)/pkg/mojito)'), c.__file__; \
	  print('sanitized module:', c.__file__)"
	$(ASAN_ENV) $(BIN)/python -m pytest -q -p no:cacheprovider $(ASAN_TESTS)
	for t in $$($(ASAN_ENV) $(BIN)/python -m fuzz list | cut -d' ' -f1); do \
	  $(ASAN_ENV) $(BIN)/python -m fuzz replay $$t --timeout 60 --out $(ASAN_DIR)/findings || exit 1; done

# Fuzz every target (the corpus, then FUZZ_N mutated inputs each); findings in build/fuzz/findings.
FUZZ_N    ?= 50000
FUZZ_JOBS ?= 2
FUZZ_SEED ?= 0
fuzz: install
	for t in $$($(BIN)/python -m fuzz list | cut -d' ' -f1); do \
	  $(BIN)/python -m fuzz run $$t -n $(FUZZ_N) --jobs $(FUZZ_JOBS) --seed $(FUZZ_SEED) || exit 1; done

# C++ micro-benchmarks (Google Benchmark), built outside the Python package.
bench-cpp: deps
	cmake -S . -B build/bench -G Ninja -DCMAKE_BUILD_TYPE=Release -DMOJITO_BUILD_PYTHON=OFF -DMOJITO_BUILD_BENCHMARKS=ON \
	  $(PCL_QUIET)
	cmake --build build/bench
	@for b in build/bench/benchmarks/cpp/bench_*; do echo "== $$b"; $$b --benchmark_min_time=0.2; done

clean:
	rm -rf build
