/* ARM semihosting (bkpt 0xAB): text to the debugger/QEMU console and an exit code.
 * Only usable under a debugger or QEMU -semihosting-config enable=on; on a bare board
 * without a debugger the bkpt faults, so only the self-test image links this. */
#ifndef PZ_SEMIHOSTING_H
#define PZ_SEMIHOSTING_H

#include <stdint.h>

void sh_write0(const char *s);
/** Stop the target with exit code `code` (SYS_EXIT_EXTENDED, reason ADP_Stopped_ApplicationExit). */
__attribute__((noreturn)) void sh_exit(int code);

#endif
