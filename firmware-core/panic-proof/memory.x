/* The smallest ECU hugdrl targets: S32K144-class Cortex-M4F, 512 KiB flash,
   64 KiB RAM. The same map boots in qemu-system-arm -M mps2-an386. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}
