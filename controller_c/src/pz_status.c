/* Names of the status word bits. See pz/pz_types.h. */
#include "pz/pz_types.h"

const char *pz_status_str(uint32_t status)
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
