/* QEMU mps2-an386: ZBT SSRAM1 at 0x00000000 holds code + vectors (the "flash"; VTOR = 0),
 * SSRAM2/3 at 0x20000000 holds data. Sizes are the FPGA's (4 MB each); the budget
 * (< 16 KB flash, < 4 KB RAM) is checked from the section sizes, not these limits. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
STACK_SIZE = DEFINED(STACK_SIZE) ? STACK_SIZE : 0x800;
INCLUDE sections_cm4.ld
/* the .ccm section of the STM32F407 (its core-coupled RAM) is plain RAM here */
SECTIONS
{
    .ccm (NOLOAD) : ALIGN(4) { *(.ccm .ccm.*) } > RAM
}
