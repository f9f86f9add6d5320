/* Section layout shared by the board linker scripts (which define FLASH, RAM and
 * STACK_SIZE). The stack is a reserved block at the end of .bss so that the RAM figure
 * of `size` (data + bss) includes it. */
ENTRY(Reset_Handler)

SECTIONS
{
    .isr_vector : ALIGN(4)
    {
        KEEP(*(.isr_vector))
    } > FLASH

    .text : ALIGN(4)
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    _sidata = LOADADDR(.data);
    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(8);
        _ebss = .;
        _sstack = .;
        . += STACK_SIZE;
        . = ALIGN(8);
        _estack = .;
    } > RAM

    /DISCARD/ : { *(.init) *(.fini) *(.comment) }
}
