/* Memory map of the MPS2 AN500 (Cortex-M7) as QEMU's mps2-an500 models it (AN385/AN386 alike):
 *   0x00000000  ZBT SSRAM1, 4 MiB: code and read-only data ("flash"); the last 4 KiB are the
 *               provisioning page (the bench key), written by the flasher, never by the image
 *   0x20000000  ZBT SSRAM2&3, 4 MiB: data, bss, the stack; no heap
 * A port to another board changes ORIGIN/LENGTH below (and nothing in the C sources). */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 0x003FF000
    PROV  (r)   : ORIGIN = 0x003FF000, LENGTH = 0x00001000
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 0x00400000
}

STACK_SIZE = 0x4000;

SECTIONS
{
    .vectors : { KEEP(*(.vectors)) } > FLASH
    .text : {
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    .provision (NOLOAD) : { __provision = .; KEEP(*(.provision)) } > PROV

    .data : {
        __data_start = .;
        *(.data*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : {
        __bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        __bss_end = .;
    } > RAM

    .stack (NOLOAD) : {
        . = ALIGN(8);
        __stack_limit = .;
        . = . + STACK_SIZE;
        __stack_top = .;
    } > RAM
}
