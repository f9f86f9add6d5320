# host_py/csrc — host-only C (POSIX): the batch engine (pz_batch.c) and the real-time loop
# (pz_rtloop.c). They are compiled into the host's cffi extension by host_py/build_cffi.py
# (`make install`); this Makefile compiles each file alone with the strict flags, both
# precisions, so host-only C is held to the same -Wall -Wextra -Werror as controller_c:
#   make -C host_py/csrc          (= check) objects in $(BUILD)/{f32,f64}/
# Variables: CC (default cc), BUILD (default build).
CC ?= cc
BUILD ?= build
CTRL := ../../controller_c
EMU := ../../hil_emulator/csrc
SRCS := pz_batch.c pz_rtloop.c
HDRS := $(wildcard *.h $(CTRL)/include/pz/*.h $(EMU)/*.h)
WARN := -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
CFLAGS := -std=c11 -D_POSIX_C_SOURCE=200809L $(WARN) -O2 -I. -I$(CTRL)/include -I$(EMU)

.PHONY: all check clean
all: check
check: $(SRCS:%.c=$(BUILD)/f32/%.o) $(SRCS:%.c=$(BUILD)/f64/%.o)

$(BUILD)/f32/%.o: %.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -c $< -o $@
$(BUILD)/f64/%.o: %.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -DPZ_REAL_DOUBLE -c $< -o $@

clean:
	rm -rf $(BUILD)
