/* QEMU mps2-an386 (AN386 = AN385 memory map with a Cortex-M4): ZBT SSRAM1 at 0x0000_0000 (4 MiB,
   the code memory; the vector table is at 0, VTOR's reset value) and ZBT SSRAM2/3 at 0x2000_0000
   (4 MiB, data). We declare only 512 KiB / 128 KiB, the STM32G474RE's sizes, so that the QEMU image
   is held to the same limits as the real part. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
