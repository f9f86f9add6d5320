/* Names of the status word bits and of the wire error codes. See pz/pz_types.h. */
#include "pz/pz_protocol.h"
#include "pz/pz_types.h"

const char *pz_status_str(pz_status_t status)
{
    if (status & PZ_FAULT_UNINIT) return "not initialised (or a NULL argument)";
    if (status & PZ_FAULT_PARAM) return "invalid parameters";
    if (status & PZ_FAULT_STATE) return "internal state corrupted (reset needed)";
    if (status & PZ_FAULT_NUMERIC) return "numeric overflow for finite inputs";
    if (status & PZ_FAULT_INPUT) return "non-finite input";
    if (status & PZ_FAULT_MASK) return "unknown fault";
    if (status & PZ_STATUS_SATURATED) return "saturated";
    if (status & PZ_STATUS_INT_HELD) return "integrator held";
    return "ok";
}

const char *pz_err_str(pz_err_t err)
{
    /* -INT_MIN overflows: take the magnitude in unsigned arithmetic */
    unsigned code = err < 0 ? 0u - (unsigned)err : (unsigned)err;
    switch (code) {
#define PZ_ERR_CASE(name, value, words) \
    case (value): return (words);
        PZ_ERRORS(PZ_ERR_CASE)
#undef PZ_ERR_CASE
    default: return "unknown error code";
    }
}
