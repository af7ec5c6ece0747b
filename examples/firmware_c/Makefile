# Example AEB firmware in C: make -C examples/firmware_c  ->  build/aeb_fw
#
# Frame packing is generated at build time from aeb_hil/dbc/vehicle.dbc by cantools into
# $(BUILD_DIR)/generated/ (never committed, never hand-written):
#   vehicle.h/.c       cantools generate_c_source --use-round --node AEB_ECU
#   vehicle_meta.h     gen_dbc_meta.py: E2EProtected flags and signal min/max
# Use the project's venv, e.g. make PYTHON=../../.venv/bin/python (CANTOOLS follows PYTHON).

PYTHON ?= python3
CANTOOLS ?= $(PYTHON) -m cantools
ifeq ($(origin CC),default)
CC := gcc
endif
BUILD_DIR ?= build
DBC ?= ../../aeb_hil/dbc/vehicle.dbc
NODE ?= AEB_ECU

GEN_DIR := $(BUILD_DIR)/generated
OBJ_DIR := $(BUILD_DIR)/obj
TARGET := $(BUILD_DIR)/aeb_fw

WARNINGS := -Wall -Wextra -Werror
CSTD := -std=c11
OPT := -O2
CPPFLAGS_ALL := -I. -I$(GEN_DIR) $(EXTRA_CPPFLAGS)
CFLAGS_ALL := $(CSTD) $(WARNINGS) $(OPT) $(EXTRA_CFLAGS)
# The I/O shell needs POSIX/Linux interfaces (clock_gettime, sigaction, timerfd, signalfd)
# that -std=c11 hides; only main.c gets the feature macro.
MAIN_CPPFLAGS := -D_GNU_SOURCE
LDLIBS := -lm
# Extra flags for the cantools-generated vehicle.c only (e.g. a -Wno-... if another cantools
# version emits code that trips a warning). Empty: cantools 45.1 + gcc 12 compile it cleanly.
GENERATED_CFLAGS ?=

SRCS := aeb_e2e.c aeb_logic.c aeb_node.c main.c
OBJS := $(addprefix $(OBJ_DIR)/,$(SRCS:.c=.o)) $(OBJ_DIR)/vehicle.o
GENERATED := $(GEN_DIR)/vehicle.h $(GEN_DIR)/vehicle.c $(GEN_DIR)/vehicle_meta.h

.PHONY: all clean generate
all: $(TARGET)

generate: $(GENERATED)

$(GEN_DIR)/vehicle.c $(GEN_DIR)/vehicle.h &: $(DBC)
	@mkdir -p $(GEN_DIR)
	$(CANTOOLS) generate_c_source --use-round --node $(NODE) -o $(GEN_DIR) $(DBC)

$(GEN_DIR)/vehicle_meta.h: $(DBC) gen_dbc_meta.py
	@mkdir -p $(GEN_DIR)
	$(PYTHON) gen_dbc_meta.py $(DBC) $(NODE) $@

$(OBJ_DIR)/vehicle.o: $(GEN_DIR)/vehicle.c $(GEN_DIR)/vehicle.h
	@mkdir -p $(OBJ_DIR)
	$(CC) $(CPPFLAGS_ALL) $(CFLAGS_ALL) $(GENERATED_CFLAGS) -c $< -o $@

$(OBJ_DIR)/main.o: main.c $(GENERATED) $(wildcard *.h)
	@mkdir -p $(OBJ_DIR)
	$(CC) $(CPPFLAGS_ALL) $(MAIN_CPPFLAGS) $(CFLAGS_ALL) -c $< -o $@

$(OBJ_DIR)/%.o: %.c $(GENERATED) $(wildcard *.h)
	@mkdir -p $(OBJ_DIR)
	$(CC) $(CPPFLAGS_ALL) $(CFLAGS_ALL) -c $< -o $@

$(TARGET): $(OBJS)
	$(CC) $(CFLAGS_ALL) $(OBJS) -o $@ $(LDLIBS)

clean:
	rm -rf $(BUILD_DIR)
