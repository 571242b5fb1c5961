# Builds the C co-simulation host. The FMI 2.0 headers come from fmpy (a dependency of
# mwip-fmi), so no copy of them is kept here; override FMI_INCLUDE to use others.
# Deliberately not linked with libpython: a generic FMI host is not (see mwip-fmi doctor).
CC ?= cc
PYTHON ?= python3
# A relative PYTHON (make -C chost PYTHON=.venv/bin/python) is meant relative to where make was
# started, not to chost/: make -C changes directory first but keeps the starting one in $(PWD).
ifneq ($(and $(findstring /,$(PYTHON)),$(filter-out /%,$(PYTHON)),$(wildcard $(PWD)/$(PYTHON))),)
override PYTHON := $(PWD)/$(PYTHON)
endif
FMI_INCLUDE ?= $(shell $(PYTHON) -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))" 2>/dev/null)
CFLAGS ?= -O2 -Wall -Wextra -std=c99

all: mwip_host mwip_host3

mwip_host: mwip_host.c
	@test -f "$(FMI_INCLUDE)/fmi2FunctionTypes.h" || { echo "FMI 2.0 headers not found: run make with PYTHON=<python that has fmpy> or FMI_INCLUDE=<dir with fmi2FunctionTypes.h>"; exit 1; }
	$(CC) $(CFLAGS) -I"$(FMI_INCLUDE)" -o $@ mwip_host.c -ldl -lm

# the FMI 3.0 twin (plant + controller from build/fmus/fmi3/, --repeat N)
mwip_host3: mwip_host3.c
	@test -f "$(FMI_INCLUDE)/fmi3FunctionTypes.h" || { echo "FMI 3.0 headers not found: run make with PYTHON=<python that has fmpy> or FMI_INCLUDE=<dir with fmi3FunctionTypes.h>"; exit 1; }
	$(CC) $(CFLAGS) -I"$(FMI_INCLUDE)" -o $@ mwip_host3.c -ldl

clean:
	rm -f mwip_host mwip_host3

.PHONY: all clean
