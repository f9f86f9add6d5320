# libFuzzer builds of the controller_c harness (clang 14, ASan + UBSan), one per precision.
#   make -C tests/fuzz            build $(BUILD)/fuzz_c_f64 and $(BUILD)/fuzz_c_f32
# Run them through tests/fuzz/run_fuzz.py (`make fuzz` at the top level).
CLANG ?= $(shell command -v clang-14 || command -v clang)
PYTHON ?= python3
BUILD ?= build
CTRL := ../../controller_c
SRCS := $(addprefix $(CTRL)/src/,pz_mrc.c pz_icsmc.c pz_csmc.c pz_ivsc.c pz_lqr.c \
          pz_observer.c pz_frame.c pz_protocol.c pz_status.c)
HDRS := $(wildcard $(CTRL)/include/pz/*.h $(CTRL)/src/*.h)
CFLAGS := -std=c11 -g -O1 -Wall -Wextra -Werror -fsanitize=fuzzer,address,undefined \
          -fno-sanitize-recover=all -I$(CTRL)/include -I$(CTRL)/src

.PHONY: all clean
all: $(BUILD)/fuzz_c_f64 $(BUILD)/fuzz_c_f32

$(BUILD)/f64/fuzz_params.h $(BUILD)/f32/fuzz_params.h: $(BUILD)/%/fuzz_params.h: gen_fuzz_params.py
	@mkdir -p $(dir $@)
	$(PYTHON) gen_fuzz_params.py $* $@

$(BUILD)/fuzz_c_f64: fuzz_controller_c.c $(SRCS) $(HDRS) $(BUILD)/f64/fuzz_params.h
	$(CLANG) $(CFLAGS) -DPZ_REAL_DOUBLE -I$(BUILD)/f64 fuzz_controller_c.c $(SRCS) -o $@
$(BUILD)/fuzz_c_f32: fuzz_controller_c.c $(SRCS) $(HDRS) $(BUILD)/f32/fuzz_params.h
	$(CLANG) $(CFLAGS) -I$(BUILD)/f32 fuzz_controller_c.c $(SRCS) -o $@

clean:
	rm -rf $(BUILD)
