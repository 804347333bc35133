# trishift — `make demo` runs the demo pipeline, `make test` runs every test.
# Both install the Debian packages they need first (target `deps`).
#   make            build bin/trishift and bin/trishift-<stage>
#   make SAN=1 test the same tests under AddressSanitizer + UBSan (build/san)
#   make SAN=thread test-threads   the threaded tests under ThreadSanitizer (build/tsan)
#   make bench      speed ratios against peers measured in the same run

SHELL := /bin/bash
CC ?= cc
BUILD := build/$(if $(SAN),$(if $(filter thread,$(SAN)),tsan,san),rel)
BIN := $(if $(SAN),$(BUILD)/bin,bin)
SANFLAGS := $(if $(filter thread,$(SAN)),-fsanitize=thread,-fsanitize=address,undefined -fno-sanitize-recover=undefined) -fno-omit-frame-pointer
OPT := $(if $(SAN),-O1 $(SANFLAGS),-O2)
# Where Debian ships .pc files the flags come from pkg-config (HDF5 and OpenBLAS
# headers live in per-variant folders); `make deps` installs pkg-config first.
DEPS_PC := hdf5 openblas cairo yaml-0.1 sqlite3 libpng
DEPS_CFLAGS := $(shell pkg-config --cflags $(DEPS_PC) 2>/dev/null)
# WERROR=1 (make test sets it): any warning fails the build.
# snprintf into bounded buffers truncates on purpose (paths are checked where it matters);
# gcc warns of it, clang has no such warning.
CC_IS_CLANG := $(shell $(CC) --version 2>/dev/null | grep -q clang && echo 1)
# No fused multiply-adds the source does not write: gcc's default for -std=c11,
# not clang's (-ffp-contract=on), and the ISA-variant tests compare bits.
CFLAGS := -std=c11 -D_GNU_SOURCE -g $(OPT) -ffp-contract=off -Wall -Wextra -Wno-missing-field-initializers $(if $(CC_IS_CLANG),,-Wno-format-truncation) $(if $(WERROR),-Werror) -Istages/lib $(DEPS_CFLAGS) -MMD -MP $(EXTRA_CFLAGS)
LDFLAGS := $(if $(SAN),$(SANFLAGS))
LIBS := -lyaml -lm

# Debian packages the build, the tests and the later stages need.
DEB_PKGS := gcc g++ make pkg-config libopenblas-dev libdnnl-dev libhdf5-dev libopenvdb-dev libboost-dev libyaml-dev libsqlite3-dev \
            libpng-dev sqlite3 procps liblapacke-dev libcairo2-dev libegl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri \
            slurmctld slurmd slurm-client libopenmpi-dev openmpi-bin

STAGES := synth import watertight sample fit normalize train classify translate extract pointnet evaluate render report
CXX ?= g++
CXXFLAGS := -std=c++17 -g $(OPT) -Wall -Wextra -Istages/lib -MMD -MP
# Stages that use the OpenVDB shim link it and OpenVDB's own dependencies.
VDB_LIBS := $(BUILD)/libts_io.a -lopenvdb -ltbb -lImath-3_1 -lstdc++ -lcairo
# Stages that draw plots or pictures link the io library's cairo side only.
PLOT_LIBS := $(BUILD)/libts_io.a -lcairo
LIBS_watertight := $(VDB_LIBS)
LIBS_sample := $(VDB_LIBS)
LIBS_fit = $(NN_LIBS) $(VDB_LIBS)
LIBS_normalize = $(NN_LIBS)
LIBS_train = $(NN_LIBS) $(PLOT_LIBS)
LIBS_classify = $(NN_LIBS) $(PLOT_LIBS)
LIBS_translate = $(NN_LIBS) $(PLOT_LIBS)
LIBS_extract = $(NN_LIBS) $(PLOT_LIBS)
LIBS_pointnet = $(NN_LIBS) $(PLOT_LIBS)
LIBS_evaluate = $(EVAL_LIBS) $(NN_LIBS) $(PLOT_LIBS)
# OpenGL through EGL off screen for the pictures, cairo to lay them out and write PNG.
RENDER_LIBS := -lEGL -lGL -lcairo
LIBS_render = $(PLOT_LIBS) $(RENDER_LIBS)
LIBS_report = $(PLOT_LIBS)

CORE_SRC := $(wildcard stages/lib/core/*.c)
GEOM_SRC := $(wildcard stages/lib/geom/*.c)
IO_SRC := $(wildcard stages/lib/io/*.cpp)
IO_CSRC := $(wildcard stages/lib/io/*.c)
NN_SRC := $(wildcard stages/lib/nn/*.c)
DIFF_SRC := $(wildcard stages/lib/diffusion/*.c)
EVAL_SRC := $(wildcard stages/lib/eval/*.c)
RUNNER_SRC := $(wildcard runner/*.c)
UNIT_SRC := $(wildcard tests/unit/test_*.c)
BENCH_SRC := $(wildcard tests/bench/bench_*.c)

obj = $(patsubst %.c,$(BUILD)/obj/%.o,$(1))
CORE_LIB := $(BUILD)/libts_core.a
GEOM_LIB := $(BUILD)/libts_geom.a
IO_LIB := $(BUILD)/libts_io.a
NN_LIB := $(BUILD)/libts_nn.a
DIFF_LIB := $(BUILD)/libts_diffusion.a
# Evaluation metrics: set metrics, bootstrap, the Fréchet distance (LAPACK's dsyevd through LAPACKE).
EVAL_LIB := $(BUILD)/libts_eval.a
EVAL_LIBS := $(EVAL_LIB) -llapacke
# The NN core links oneDNN and OpenBLAS (GEMM, see nn/gemm.h) and HDF5 (weights, checkpoints, planes).
# MPI=1 (the default) builds data-parallel training over OpenMPI (nn/dist.h); MPI=0 builds without it.
MPI ?= 1
MPI_CFLAGS := $(if $(filter 1,$(MPI)),-DTS_WITH_MPI $(shell pkg-config --cflags ompi-c 2>/dev/null))
MPI_LIBS := $(if $(filter 1,$(MPI)),$(shell pkg-config --libs ompi-c 2>/dev/null))
NN_LIBS := $(DIFF_LIB) $(NN_LIB) $(shell pkg-config --libs hdf5 2>/dev/null) -ldnnl -lgomp $(shell pkg-config --libs openblas 2>/dev/null) $(MPI_LIBS)
UNIT_BINS := $(patsubst tests/unit/%.c,$(BUILD)/tests/%,$(UNIT_SRC))
BENCH_BINS := $(patsubst tests/bench/%.c,$(BUILD)/bench/%,$(BENCH_SRC))
STAGE_BINS := $(patsubst %,$(BIN)/trishift-%,$(STAGES))

.PHONY: all build deps test test-threads demo bench fuzz clean
all: build
build: $(BIN)/trishift $(STAGE_BINS) $(UNIT_BINS) $(BENCH_BINS)

deps:
	@missing=$$(for p in $(DEB_PKGS); do \
	    dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "deps: installing:" $$missing; \
	  if [ "$$(id -u)" != 0 ]; then echo "deps: run as root (apt-get install$$(printf ' %s' $$missing))" >&2; exit 1; fi; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi

# The NN kernels: vectorised at -O3 (each in ISA variants, core/isa.h) and
# threaded with OpenMP, the runtime oneDNN's sgemm uses too. -fno-math-errno
# and -fno-trapping-math let sqrtf and selects vectorise; they change no result.
# Under clang the OpenMP loops stay serial (-fopenmp=libgomp parses the pragmas
# without threading them): clang's OpenMP needs LLVM's libomp, and a second
# OpenMP runtime beside the libgomp that Debian's oneDNN uses is not supported.
$(BUILD)/obj/stages/lib/nn/%.o: CFLAGS += $(if $(SAN),,-O3) $(if $(CC_IS_CLANG),-fopenmp=libgomp,-fopenmp) -fno-math-errno -fno-trapping-math $(MPI_CFLAGS)
# the test helpers' headers are for test programs only
$(BUILD)/obj/tests/%.o: CFLAGS += -Itests
$(BUILD)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/obj/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -c $< -o $@

$(IO_LIB): $(patsubst %.cpp,$(BUILD)/obj/%.o,$(IO_SRC)) $(call obj,$(IO_CSRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^

$(CORE_LIB): $(call obj,$(CORE_SRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^
$(GEOM_LIB): $(call obj,$(GEOM_SRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^
$(NN_LIB): $(call obj,$(NN_SRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^
$(DIFF_LIB): $(call obj,$(DIFF_SRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^
$(EVAL_LIB): $(call obj,$(EVAL_SRC))
	@mkdir -p $(dir $@)
	ar rcs $@ $^

# Each stage embeds its interface schema, so --help and parsing match the
# file the runner validates pipelines against.
$(BUILD)/gen/schema_%.S: schemas/stages/%.yaml
	@mkdir -p $(dir $@)
	printf '.section .rodata\n.global ts_stage_schema_text\nts_stage_schema_text:\n.incbin "%s"\n.byte 0\n.section .note.GNU-stack,"",@progbits\n' $< > $@
$(BUILD)/gen/schema_%.o: $(BUILD)/gen/schema_%.S schemas/stages/%.yaml
	$(CC) -c $< -o $@

.SECONDARY:
.SECONDEXPANSION:
$(BIN)/trishift-%: $$(call obj,$$(wildcard stages/$$*/*.c)) $(BUILD)/gen/schema_%.o $(GEOM_LIB) $(CORE_LIB) $$(if $$(LIBS_$$*),$(IO_LIB) $(NN_LIB) $(DIFF_LIB) $(EVAL_LIB))
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -o $@ $(filter %.o,$^) $(LIBS_$*) $(GEOM_LIB) $(CORE_LIB) $(LIBS) -lpthread

$(BIN)/trishift: $(call obj,$(RUNNER_SRC)) $(CORE_LIB)
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -o $@ $^ -lsqlite3 $(LIBS) -lpthread

$(BUILD)/tests/%: $(BUILD)/obj/tests/unit/%.o $(EVAL_LIB) $(DIFF_LIB) $(NN_LIB) $(GEOM_LIB) $(CORE_LIB) $(IO_LIB)
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -o $@ $< $(EVAL_LIBS) $(NN_LIBS) $(GEOM_LIB) $(CORE_LIB) $(VDB_LIBS) $(RENDER_LIBS) $(LIBS) -lpthread

$(BUILD)/bench/%: $(BUILD)/obj/tests/bench/%.o $(DIFF_LIB) $(NN_LIB) $(GEOM_LIB) $(CORE_LIB) $(IO_LIB)
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -o $@ $< $(NN_LIBS) $(GEOM_LIB) $(CORE_LIB) $(VDB_LIBS) $(LIBS) -lpthread

test: deps
	@$(MAKE) --no-print-directory -j$$(nproc) WERROR=1 build
	@BIN=$(BIN) BUILD=$(BUILD) bash tests/run.sh
	@$(if $(SAN),,$(MAKE) --no-print-directory SAN=thread test-threads)

# ThreadSanitizer over the tests whose code runs threads (make SAN=thread
# test-threads; make test runs it last): the parallel-for pool, the threaded
# geometry kernels, the stage contract's signal thread. OpenMP code (nn) is
# left out: Debian's libgomp is not instrumented, so TSan cannot see its barriers.
TSAN_TESTS := test_core test_kernels test_geom
test-threads: deps
	@$(MAKE) --no-print-directory -j$$(nproc) WERROR=1 $(patsubst %,$(BUILD)/tests/%,$(TSAN_TESTS))
	@bad=0; for t in $(TSAN_TESTS); do \
	  TSAN_OPTIONS=halt_on_error=1 $(BUILD)/tests/$$t >$(BUILD)/$$t.tsan.log 2>&1; rc=$$?; \
	  printf '%-16s exit %d, %s\n' $$t $$rc "$$(grep -c '^WARNING: ThreadSanitizer' $(BUILD)/$$t.tsan.log) sanitizer reports, $$(tail -1 $(BUILD)/$$t.tsan.log)"; \
	  if [ $$rc != 0 ] || grep -q '^WARNING: ThreadSanitizer' $(BUILD)/$$t.tsan.log; then bad=1; grep -A12 '^WARNING: ThreadSanitizer' $(BUILD)/$$t.tsan.log | head -40; fi; \
	done; exit $$bad

# the demo builds only the runner and the stages, in parallel
demo: deps
	@$(MAKE) --no-print-directory -j$$(nproc) $(BIN)/trishift $(STAGE_BINS)
	@set -o pipefail; $(BIN)/trishift run pipelines/demo.yaml --threads $$(nproc) | tee $(BUILD)/demo.out
	@echo "demo: the report: $$(awk -F'\t' '$$1 == "report.report" { print $$2 }' $(BUILD)/demo.out)/report.html"
	@echo "demo: 'bin/trishift status pipelines/demo.yaml' shows each step"

# Peers for make bench: Debian's Python with the libraries it compares against.
BENCH_PKGS := python3-numpy python3-scipy python3-skimage python3-h5py python3-torch
bench: deps
	@missing=$$(for p in $(BENCH_PKGS); do \
	    dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then echo "bench: installing:" $$missing; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; fi
	@$(MAKE) --no-print-directory build
	@BUILD=$(BUILD) bash tests/bench.sh $(BENCH)

# Fuzzing (separate from make test): libFuzzer with ASan, one binary per mesh
# reader and one for the YAML loader, each run FUZZ_SECONDS on the corpus.
FUZZ_SECONDS ?= 60
FUZZ_FLAGS := -fsanitize=fuzzer,address,undefined -g -O1 -std=c11 -D_GNU_SOURCE -Istages/lib
FUZZ_LIBSRC := $(GEOM_SRC) $(CORE_SRC)
fuzz: deps
	@command -v clang >/dev/null || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq clang)
	@mkdir -p build/fuzz
	@set -e; for f in obj off ply stl; do \
	  F=$$(echo $$f | tr a-z A-Z); \
	  clang $(FUZZ_FLAGS) -DFUZZ_FORMAT=MESH_FMT_$$F tests/fuzz/fuzz_mesh.c $(FUZZ_LIBSRC) -lyaml -lm -o build/fuzz/fuzz_$$f; \
	  rm -rf build/fuzz/corpus_$$f; mkdir -p build/fuzz/corpus_$$f; \
	  cp tests/data/meshes/good/*.$$f tests/data/meshes/bad/*.$$f build/fuzz/corpus_$$f/ 2>/dev/null || true; \
	  echo "fuzz: $$f reader for $(FUZZ_SECONDS) s"; \
	  build/fuzz/fuzz_$$f -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 -artifact_prefix=build/fuzz/crash_$$f- build/fuzz/corpus_$$f 2>&1 | tail -1; \
	done
	@clang $(FUZZ_FLAGS) tests/fuzz/fuzz_yaml.c $(FUZZ_LIBSRC) -lyaml -lm -o build/fuzz/fuzz_yaml
	@rm -rf build/fuzz/corpus_yaml; mkdir -p build/fuzz/corpus_yaml; cp pipelines/*.yaml schemas/stages/*.yaml tests/data/bad-pipelines/*.yaml build/fuzz/corpus_yaml/
	@echo "fuzz: YAML loader for $(FUZZ_SECONDS) s"
	@build/fuzz/fuzz_yaml -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 -artifact_prefix=build/fuzz/crash_yaml- build/fuzz/corpus_yaml 2>&1 | tail -1

clean:
	rm -rf build bin

-include $(shell find build -name '*.d' 2>/dev/null)
