# wiprig C protocol library: build and test on the host.
#
#   make -C protocol/c test    build every variant and run the tests (non-zero exit on any failure)
#   make -C protocol/c lib     build/libwiprig_proto.a (default options)
#   make -C protocol/c clean
#
# Everything is built under build/ (gitignored). Variants (see README.md):
#   table    default: 256-entry CRC table, 16-bit octet words (as on the C28x)
#   bitwise  -DWP_CRC_BITWISE (table-free CRC)
#   nibble   -DWP_CRC_NIBBLE (16-entry table)
#   hook     WP_CRC16_HOOK routed to a test function via WP_CONFIG_HEADER
#   octet8   uint_least8_t octets and 64-bit counters (a host byte-array build)
#   asan     default options under AddressSanitizer + UBSan (only if the compiler supports them)

CC = gcc
WARN = -std=c99 -pedantic -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow \
       -Wcast-qual -Wstrict-prototypes -Wmissing-prototypes -Wundef -Wpointer-arith
CFLAGS = -O2 -g
BUILD = build
VECTORS = ../vectors

SRCS = $(wildcard src/*.c)
HDRS = $(wildcard include/*.h) $(wildcard test/*.h)
TEST_SRC = test/test_proto.c

DEFS_table =
DEFS_bitwise = -DWP_CRC_BITWISE
DEFS_nibble = -DWP_CRC_NIBBLE
DEFS_hook = -DWP_CONFIG_HEADER='"hook_config.h"'
DEFS_octet8 = -DWP_OCTET_T=uint_least8_t -DWP_COUNTER_T=uint_least64_t
DEFS_asan = -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

VARIANTS = table bitwise nibble hook octet8
# Probe: the sanitizers must link *and* run here (LeakSanitizer fails under some ptrace/container setups).
HAVE_ASAN := $(shell t=$$(mktemp) && printf 'int main(void){return 0;}\n' | \
	$(CC) -fsanitize=address,undefined -x c - -o $$t >/dev/null 2>&1 && $$t >/dev/null 2>&1 && echo yes; \
	rm -f $$t)
ifeq ($(HAVE_ASAN),yes)
VARIANTS += asan
endif

BINS = $(VARIANTS:%=$(BUILD)/%/test_proto)

.PHONY: all test lib clean
.DELETE_ON_ERROR:

all: test

$(BUILD)/%/test_proto: $(SRCS) $(TEST_SRC) $(HDRS) Makefile
	@mkdir -p $(@D)
	$(CC) $(WARN) $(CFLAGS) $(DEFS_$*) -Iinclude -Itest $(SRCS) $(TEST_SRC) -o $@

test: $(BINS)
	@set -e; for v in $(VARIANTS); do \
		echo "== variant $$v"; \
		$(BUILD)/$$v/test_proto $(VECTORS); \
	done; \
	echo "== C protocol tests passed: $(VARIANTS)"

$(BUILD)/lib/%.o: src/%.c $(HDRS) Makefile
	@mkdir -p $(@D)
	$(CC) $(WARN) $(CFLAGS) -Iinclude -c $< -o $@

lib: $(BUILD)/libwiprig_proto.a

$(BUILD)/libwiprig_proto.a: $(SRCS:src/%.c=$(BUILD)/lib/%.o)
	$(AR) rcs $@ $^

clean:
	rm -rf $(BUILD)
