/**
 * @file fw_params.h
 * @brief Firmware-specific parameter ids (ParamGet / ParamSet / ParamValue, value f32).
 *
 * The protocol's own ids (pz_protocol.h: WATCHDOG_MS, VOLTAGE_LIMIT, ...) are below
 * 0x1000. The controller and observer parameters are uploaded word by word into staged
 * copies of the C structs, then applied with a commit (docs/firmware.md "Parameters"):
 *
 *   FW_CTRL_<MEMBER>         a named member of the staged pz_icsmc_params_t: ids from
 *                            FW_PARAM_CTRL_WORD in member order, one per 4-byte word
 *                            (FW_PARAM_LIST in fw_param_ids.h, which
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

#include <stddef.h>
#include <stdint.h>

#include "fw_param_ids.h" /* generated: tools/gen_param_ids.py (FW_PARAM_LIST) */
#include "pz/pz_icsmc.h"
#include "pz/pz_observer.h"

/* ---- FW_PARAM_LIST expanded ---------------------------------------------------------- */
#define FW_NO_S(T, type, word, words, commit)
#define FW_NO_X(T, NAME, member, id, is_int)

/* the struct of a tag (fw_CTRL_t, fw_OBS_t) and its ids: FW_PARAM_<T>_WORD (first word),
 * FW_<T>_N (words), FW_PARAM_<T>_COMMIT */
#define FW_STRUCT_S(T, type, word, words, commit) \
    typedef type fw_##T##_t;                      \
    enum { FW_PARAM_##T##_WORD = (word), FW_##T##_N = (words), FW_PARAM_##T##_COMMIT = (commit) };
FW_PARAM_LIST(FW_STRUCT_S, FW_NO_X)

/* a member's id: FW_<T>_<NAME>, the id of its first 4-byte word */
#define FW_ID_X(T, NAME, member, id, is_int) FW_##T##_##NAME = (id),
enum { FW_PARAM_LIST(FW_NO_S, FW_ID_X) };

/* the ids are the layout: word i of a struct is the 4 bytes at offset 4 i (a stale
 * fw_param_ids.h fails here) */
#define FW_WORDS(T, member) (sizeof(((fw_##T##_t *)0)->member) / 4u)
#define FW_CHECK_X(T, NAME, member, id, is_int)                                              \
    _Static_assert(offsetof(fw_##T##_t, member) == 4u * ((id) - FW_PARAM_##T##_WORD),      \
                   "fw_param_ids.h is stale (" #T "." #member "): run gen_param_ids.py");
FW_PARAM_LIST(FW_NO_S, FW_CHECK_X)

/** One named member: its first id, byte offset in its struct, 4-byte words (its ids are
 *  id .. id + words - 1, row-major), integer or float. */
typedef struct {
    uint16_t id;
    uint16_t offset;
    uint8_t words;
    uint8_t is_int;
} fw_param_entry_t;

/* every member of every struct (the ids of the structs do not overlap) */
#define FW_ROW_X(T, NAME, member, id, is_int) \
    {(id), (uint16_t)offsetof(fw_##T##_t, member), (uint8_t)FW_WORDS(T, member), is_int##u},
static const fw_param_entry_t fw_param_members[] = {FW_PARAM_LIST(FW_NO_S, FW_ROW_X)};
#define FW_PARAM_MEMBERS_N (sizeof fw_param_members / sizeof fw_param_members[0])

#define FW_CTRL_WORDS (sizeof(pz_icsmc_params_t) / 4u)
#define FW_OBS_WORDS (sizeof(pz_observer_params_t) / 4u)
_Static_assert(FW_CTRL_N == FW_CTRL_WORDS, "fw_param_ids.h is stale: run gen_param_ids.py");
_Static_assert(FW_OBS_N == FW_OBS_WORDS, "fw_param_ids.h is stale: run gen_param_ids.py");

_Static_assert(sizeof(pz_real) == 4, "the firmware is a float32 build");
_Static_assert(sizeof(pz_icsmc_params_t) == 50u * 4u, "pz_icsmc_params_t layout changed");
_Static_assert(sizeof(pz_observer_params_t) == 73u * 4u, "pz_observer_params_t layout changed");

#endif /* PZ_FW_PARAMS_H */
