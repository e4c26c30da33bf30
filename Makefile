# shdda -- SH-body DDA toolkit.  See README.md.
#
#   make            build library (static + shared) and tools into build/
#   make deps       install the Debian packages listed in deps/debian-packages.txt
#   make test       unit + tool tests, then the same under ASan+UBSan;
#                   ends with one line "N passed, M failed"
#   make bench      benchmarks (bench/), results appended to build/bench/
#   make demo       the pipeline on the shipped real grains
#   make install PREFIX=/usr/local
#
# NATIVE=1 (default) builds for this CPU (-march=native); NATIVE=0 is the
# portable x86-64 fallback.  No -ffast-math anywhere: results must be IEEE.

VERSION   := 0.1.0
PREFIX    ?= /usr/local
NATIVE    ?= 1
BUILD     ?= build
SAN       ?= 0

CC        ?= cc
ifeq ($(CC),cc)
CC        := gcc
endif

PKGS      := gsl hdf5
PKG_CFLAGS := $(shell pkg-config --cflags $(PKGS) 2>/dev/null)
# GSL's own reference CBLAS (-lgslcblas) is dropped and -lblas is linked
# first (kept even if unused): libgsl.so itself needs libgslcblas, and the
# dynamic loader resolves cblas_* in load order, so the system BLAS must load
# before libgsl or every cblas_* call (ours and GSL's) lands in the slow
# reference CBLAS.  Debian's libblas (OpenBLAS or Netlib) exports CBLAS.
PKG_LIBS   := $(filter-out -lgslcblas,$(shell pkg-config --libs $(PKGS) 2>/dev/null))

ifeq ($(NATIVE),1)
ARCH_FLAGS := -march=native
else
ARCH_FLAGS := -march=x86-64 -mtune=generic
endif

OPT       := -O2
ifeq ($(SAN),1)
OPT       := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined
SAN_LD    := -fsanitize=address,undefined
endif

# -fno-math-errno: nothing reads errno after a math call; sqrt then inlines
# and vectorises (results unchanged: IEEE sqrt is correctly rounded either
# way).  Not -ffast-math: no reassociation, no flush to zero.
CFLAGS_ALL := -std=gnu11 $(OPT) $(ARCH_FLAGS) -fno-math-errno -fopenmp -Wall -Wextra -Werror \
              -Wno-unknown-pragmas -fPIC -Iinclude $(PKG_CFLAGS) \
              -DSH_VERSION_STRING=\"$(VERSION)\" $(CFLAGS)
LDLIBS_ALL := -Wl,--push-state,--no-as-needed -lblas -Wl,--pop-state $(PKG_LIBS) -llapacke -llapack -lblas -lz -lm -fopenmp $(SAN_LD) $(LDLIBS)

LIB_SRC   := $(sort $(wildcard lib/*.c))
LIB_OBJ   := $(patsubst lib/%.c,$(BUILD)/obj/lib/%.o,$(LIB_SRC))
HDRS      := $(wildcard include/*.h include/shdda/*.h) $(wildcard lib/*.h)
TOOL_SRC  := $(sort $(wildcard tools/sh-*.c))
TOOLS     := $(patsubst tools/%.c,$(BUILD)/bin/%,$(TOOL_SRC))
TOOL_COMMON_SRC := $(filter-out $(TOOL_SRC),$(wildcard tools/*.c))
TOOL_COMMON_OBJ := $(patsubst tools/%.c,$(BUILD)/obj/tools/%.o,$(TOOL_COMMON_SRC))
UNIT_SRC  := $(sort $(wildcard tests/unit/test_*.c))
UNITS     := $(patsubst tests/unit/%.c,$(BUILD)/tests/%,$(UNIT_SRC))
UNIT_COMMON_SRC := $(filter-out $(UNIT_SRC),$(wildcard tests/unit/*.c))
BENCH_SRC := $(sort $(wildcard bench/bench_*.c))
BENCHES   := $(patsubst bench/%.c,$(BUILD)/bench/%,$(BENCH_SRC))

STATIC    := $(BUILD)/lib/libshdda.a
SHARED    := $(BUILD)/lib/libshdda.so.$(VERSION)

.PHONY: fuzz all deps check-deps test test-normal test-san unit bench demo install clean
.DELETE_ON_ERROR:
.SECONDARY:

all: $(STATIC) $(SHARED) $(TOOLS)

$(BUILD)/obj/lib/%.o: lib/%.c $(HDRS) | check-deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_ALL) -c $< -o $@

# The point query's basin check tests its candidate cells in one vector pass
# of compare-and-selects (lib/proj_cells.c), which GCC if-converts for AVX2
# only without trapping math (AVX-512 masks do not need it; without either
# the pass runs scalar).  Nothing here reads floating-point exception flags,
# and the flag changes no value (no reassociation, no finite-math
# assumption).  That file alone: on all of project.c it made the paper's
# method (the baseline) 13 % slower on x86-64-v3, library-wide the pair
# search 3 %.
$(BUILD)/obj/lib/proj_cells.o: CFLAGS_ALL += -fno-trapping-math

$(BUILD)/obj/tools/%.o: tools/%.c $(HDRS) $(wildcard tools/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_ALL) -Itools -c $< -o $@

$(STATIC): $(LIB_OBJ)
	@mkdir -p $(dir $@)
	rm -f $@
	ar rcs $@ $^

$(SHARED): $(LIB_OBJ)
	@mkdir -p $(dir $@)
	$(CC) -shared -Wl,-soname,libshdda.so.0 -o $@ $^ $(LDLIBS_ALL)
	ln -sf libshdda.so.$(VERSION) $(BUILD)/lib/libshdda.so.0
	ln -sf libshdda.so.$(VERSION) $(BUILD)/lib/libshdda.so

$(BUILD)/bin/%: $(BUILD)/obj/tools/%.o $(TOOL_COMMON_OBJ) $(STATIC)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_ALL) -o $@ $^ $(LDLIBS_ALL)

$(BUILD)/tests/%: tests/unit/%.c $(UNIT_COMMON_SRC) $(wildcard tests/unit/*.h) $(STATIC)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_ALL) -Itests/unit -o $@ $< $(UNIT_COMMON_SRC) $(STATIC) $(LDLIBS_ALL)

$(BUILD)/bench/%: bench/%.c $(wildcard bench/*.h) $(STATIC)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_ALL) -Ibench -o $@ $< $(STATIC) $(LDLIBS_ALL)

unit: $(UNITS) $(TOOLS)

# ---- dependencies --------------------------------------------------------
# The one list of Debian packages is deps/debian-packages.txt.
deps:
	@sh deps/install.sh

check-deps:
	@sh deps/install.sh --check

# ---- tests ---------------------------------------------------------------
# Runs the normal build's tests, then a sanitizer build's, and prints one
# combined line "N passed, M failed" last.
test: deps
	@$(MAKE) --no-print-directory -j2 all unit BUILD=build
	@$(MAKE) --no-print-directory -j2 all unit BUILD=build-san SAN=1
	@sh tests/run.sh build build-san

bench: all
	@$(MAKE) --no-print-directory $(BENCHES)
	@sh bench/run.sh $(BUILD)

demo: deps all
	@sh pipelines/demo.sh $(BUILD)/bin

install: all
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/lib/pkgconfig \
	  $(DESTDIR)$(PREFIX)/include/shdda $(DESTDIR)$(PREFIX)/share/man/man1 \
	  $(DESTDIR)$(PREFIX)/share/shdda/python
	install -m 755 $(TOOLS) $(DESTDIR)$(PREFIX)/bin/
	install -m 644 $(STATIC) $(DESTDIR)$(PREFIX)/lib/
	install -m 755 $(SHARED) $(DESTDIR)$(PREFIX)/lib/
	ln -sf libshdda.so.$(VERSION) $(DESTDIR)$(PREFIX)/lib/libshdda.so.0
	ln -sf libshdda.so.$(VERSION) $(DESTDIR)$(PREFIX)/lib/libshdda.so
	install -m 644 include/shdda.h $(DESTDIR)$(PREFIX)/include/
	install -m 644 include/shdda/*.h $(DESTDIR)$(PREFIX)/include/shdda/
	install -m 644 man/*.1 $(DESTDIR)$(PREFIX)/share/man/man1/
	-install -m 644 python/*.py $(DESTDIR)$(PREFIX)/share/shdda/python/
	sed -e 's|@PREFIX@|$(PREFIX)|g' -e 's|@VERSION@|$(VERSION)|g' \
	  shdda.pc.in > $(DESTDIR)$(PREFIX)/lib/pkgconfig/shdda.pc

# libFuzzer + ASan/UBSan harnesses in fuzz/ (clang; not part of make test):
#   make fuzz FUZZ=tiff FUZZ_SECONDS=300
FUZZ         ?= tiff
FUZZ_SECONDS ?= 120
fuzz:
	@mkdir -p build-fuzz/corpus-$(FUZZ)
	clang -std=gnu11 -O1 -g -fsanitize=fuzzer,address,undefined \
	    -fno-sanitize-recover=undefined -fopenmp=libgomp -Iinclude $(PKG_CFLAGS) \
	    -DSH_VERSION_STRING=\"$(VERSION)\" fuzz/fuzz_$(FUZZ).c $(LIB_SRC) \
	    -o build-fuzz/fuzz_$(FUZZ) $(LDLIBS_ALL) -lgomp
	/usr/bin/python3 fuzz/make_seeds.py build-fuzz/seeds-$(FUZZ)
	build-fuzz/fuzz_$(FUZZ) -max_total_time=$(FUZZ_SECONDS) -max_len=4096 \
	    -timeout=10 build-fuzz/corpus-$(FUZZ) build-fuzz/seeds-$(FUZZ)

clean:
	rm -rf build build-san build-fuzz
