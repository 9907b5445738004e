/* STM32G474RE (RM0440, DS12288): 512 KiB flash at 0x0800_0000; 96 KiB SRAM1 + 32 KiB SRAM2
   contiguous at 0x2000_0000 (SRAM2 is also aliased at 0x2001_8000) = 128 KiB; CCM SRAM (32 KiB at
   0x1000_0000) is left unused. The stack (cortex-m-rt: top of RAM, growing down) takes what .data
   and .bss leave; the project's static RAM budget (32 KiB) is checked by scripts/firmware-build. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
