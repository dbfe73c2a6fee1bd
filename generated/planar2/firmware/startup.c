/* Bare-metal start-up for the mps2-an386 (Cortex-M4F) that QEMU emulates: vector table, copy .data,
 * zero .bss, enable the FPU, run main. The budget and PIL harnesses link it, and every package with
 * controllers ships it as firmware/startup.c (replace it with your part's start-up code). SysTick
 * goes to SysTick_Handler, which the firmware example defines; without one it is a fault. */
#include <stdint.h>
/* linker-script symbols, as arrays: their addresses are what matters */
extern uint32_t _estack[], _sidata[], _sdata[], _edata[], _sbss[], _ebss[];
int main(void);
void reset_handler(void);
static void fault_handler(void)
{
  for (;;) {
  }
}
__attribute__((weak)) void SysTick_Handler(void)
{
  fault_handler();
}
__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
  (void (*)(void))(uintptr_t)_estack, reset_handler, fault_handler, fault_handler,
  fault_handler, fault_handler, fault_handler, 0, 0, 0, 0,
  fault_handler, fault_handler, 0, fault_handler, SysTick_Handler};
void reset_handler(void)
{
  /* word counts from the linker's addresses (not pointer comparisons across distinct objects) */
  const uintptr_t data_words = ((uintptr_t)_edata - (uintptr_t)_sdata) / 4u;
  const uintptr_t bss_words = ((uintptr_t)_ebss - (uintptr_t)_sbss) / 4u;
  uintptr_t i;
  for (i = 0; i < data_words; ++i) {
    _sdata[i] = _sidata[i];
  }
  for (i = 0; i < bss_words; ++i) {
    _sbss[i] = 0u;
  }
  *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20); /* CPACR: enable CP10/CP11 (FPU) */
  __asm volatile("dsb\n isb");
  main();
  for (;;) {
  }
}
