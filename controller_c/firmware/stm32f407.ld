/* STM32F407xG: 1 MB flash at 0x08000000 (aliased at 0 when booting from flash),
 * 128 KB SRAM1+2 at 0x20000000, the 64 KB CCM at 0x10000000 (CPU only, no DMA): the
 * .ccm section (NOLOAD, not zeroed: tables written before use, e.g. the learning's). */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}
STACK_SIZE = DEFINED(STACK_SIZE) ? STACK_SIZE : 0x800;
INCLUDE sections_cm4.ld
SECTIONS
{
    .ccm (NOLOAD) : ALIGN(4) { *(.ccm .ccm.*) } > CCM
}
