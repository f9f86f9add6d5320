/**
 * @file fw_params.h
 * @brief Firmware-specific parameter ids (ParamGet / ParamSet / ParamValue, value f32).
 *
 * The protocol's own ids (pz_protocol.h: WATCHDOG_MS, VOLTAGE_LIMIT, ...) are below
 * 0x1000. The controller and observer parameters are uploaded word by word into staged
 * copies of the C structs, then applied with a commit (docs/firmware.md "Parameters"):
 *
 *   FW_CTRL_<MEMBER>         a named member of the staged pz_icsmc_params_t (id =
 *                            FW_PARAM_CTRL_WORD + its index in fw_param_ids.h, which
 *                            tools/gen_param_ids.py generates from the header: the
 *                            firmware finds the member by offsetof, the host by name)
 *   FW_PARAM_CTRL_COMMIT     set 1: validate (pz_icsmc_check_params) and apply, output 0 V
 *                            until the next request, which resets and RESYNCs; set 0:
 *                            reload the build-time defaults into the staging copy;
 *                            BAD_PARAM if invalid (nothing applied). get: latched init
 *                            fault bits (1 controller, 2 observer), 0 = none.
 *   FW_OBS_<MEMBER>          a named member of the staged pz_observer_params_t
 *   FW_PARAM_OBS_COMMIT      the same for the observer (pz_observer_check_params)
 *
 * Float words carry the float32 value; the integer words (use_fhat, antiwindup,
 * mrc.n_elements; channel_mask, use_mrc, mrc.n_elements) carry the integer as a float
 * (exact, 0..2^24). The word order is the struct layout: every member is 4 bytes
 * (pz_real = float, uint32_t), so there is no padding; checked below.
 */
#ifndef PZ_FW_PARAMS_H
#define PZ_FW_PARAMS_H

#include "fw_param_ids.h" /* generated: tools/gen_param_ids.py */
#include "pz/pz_icsmc.h"
#include "pz/pz_observer.h"

#define FW_CTRL_WORDS (sizeof(pz_icsmc_params_t) / 4u)
#define FW_OBS_WORDS (sizeof(pz_observer_params_t) / 4u)
_Static_assert(FW_CTRL_N == FW_CTRL_WORDS, "fw_param_ids.h is stale: run gen_param_ids.py");
_Static_assert(FW_OBS_N == FW_OBS_WORDS, "fw_param_ids.h is stale: run gen_param_ids.py");

_Static_assert(sizeof(pz_real) == 4, "the firmware is a float32 build");
_Static_assert(sizeof(pz_icsmc_params_t) == 50u * 4u, "pz_icsmc_params_t layout changed");
_Static_assert(sizeof(pz_observer_params_t) == 73u * 4u, "pz_observer_params_t layout changed");

#endif /* PZ_FW_PARAMS_H */
