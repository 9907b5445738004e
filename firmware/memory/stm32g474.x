/* STM32G474RE (RM0440 "Embedded SRAM" and memory map, DS12288; a category 3 device):
     flash     512 KiB  0x0800_0000
     SRAM1      80 KiB  0x2000_0000 .. 0x2001_3FFF
     SRAM2      16 KiB  0x2001_4000 .. 0x2001_7FFF  (contiguous with SRAM1; parity, kept in Stop)
     CCM SRAM   32 KiB  0x1000_0000 .. 0x1000_7FFF  (zero wait states on I-Code/D-Code), ALSO
                        aliased at 0x2001_8000 .. 0x2001_FFFF, right above SRAM2.
   RAM is SRAM1 + SRAM2 only (96 KiB): it must not run into the CCM alias at 0x2001_8000, or
   .bss or the stack would share bytes with whatever a later change puts into CCM SRAM (the
   "hot code in CCM SRAM" plan in docs/firmware.md) through its other address.
   Stack: cortex-m-rt's default, the top of RAM (_stack_start = 0x2001_8000, the end of SRAM2),
   growing down toward .bss; it gets what .data/.bss leave of the 96 KiB (the static RAM budget,
   32 KiB, is checked by scripts/firmware-build). The assertion below holds it there.
   CCM: declared as its own region (at its I-Code address, for code), unused today; a section
   placed there must be copied from flash at start-up (cortex-m-rt's __pre_init or the entry
   function) before anything in it runs. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 512K
  RAM    : ORIGIN = 0x20000000, LENGTH = 96K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 32K
}

/* Region start addresses for code that places data or code explicitly. */
_sram1_start = 0x20000000;
_sram2_start = 0x20014000;
_ccmram_alias_start = 0x20018000;

ASSERT(ORIGIN(RAM) + LENGTH(RAM) == _ccmram_alias_start,
  "memory.x: RAM must end where the CCM SRAM alias begins (SRAM1 + SRAM2 = 96 KiB)");
ASSERT(_stack_start <= _ccmram_alias_start,
  "memory.x: the stack must start below the CCM SRAM alias at 0x2001_8000");
