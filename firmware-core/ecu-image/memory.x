/* hugdrl ECU image memory map (S32K144 / STM32F4 class, as emulated by
   qemu-system-arm -M mps2-an386):
   - FLASH: the code partition. 512 KiB: the link fails if code and
     constants would not fit the smallest target part.
   - WEIGHTS: the weight partition, written separately (QEMU: -device
     loader; a real ECU: its calibration flash sector). Layout: u32 LE
     length, then the blob. 1 MiB here; a 512 KiB part holds 448 KiB of it.
   - RAM: 64 KiB, the smallest target part's SRAM. */
MEMORY
{
  FLASH   : ORIGIN = 0x00000000, LENGTH = 512K
  WEIGHTS : ORIGIN = 0x00100000, LENGTH = 1M
  RAM     : ORIGIN = 0x20000000, LENGTH = 64K
}

__weights_start = ORIGIN(WEIGHTS);
__weights_length = LENGTH(WEIGHTS);
