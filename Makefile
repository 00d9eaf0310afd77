# The README's two commands (make demo, make test) and a plain build. CMake presets do the work.
PRESET ?= release
BUILD_DIR := $(if $(filter release,$(PRESET)),build,build-$(if $(filter asan-ubsan,$(PRESET)),asan,$(PRESET)))
JOBS ?= $(shell nproc)
# PoCL's own kernel cache, kept across clones and CI runs on the same machine.
export POCL_CACHE_DIR ?= $(HOME)/.cache/holocap/pocl
export CCACHE_DIR ?= $(HOME)/.cache/ccache
# Relative paths in the cache key, so a fresh clone in another folder reuses the cache.
export CCACHE_BASEDIR ?= $(CURDIR)
# -g puts the build directory into the hash by default; without this a new clone never hits.
export CCACHE_NOHASHDIR ?= 1

.PHONY: all build configure deps test demo bench clean format-check

all: build

deps:
	bash scripts/install-deps.sh

$(BUILD_DIR)/build.ninja:
	cmake --preset $(PRESET)

configure: $(BUILD_DIR)/build.ninja

build: configure
	cmake --build --preset $(PRESET) -j $(JOBS)

test: deps
	$(MAKE) build
	ctest --preset $(PRESET)

demo: deps
	$(MAKE) build
	bash scripts/demo.sh $(BUILD_DIR)

bench: deps
	$(MAKE) build
	bash scripts/bench.sh $(BUILD_DIR)

clean:
	rm -rf build build-debug build-asan
