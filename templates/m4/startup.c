/* Bare-metal start-up for the mps2-an386 (Cortex-M4F) budget harness: copy .data, zero .bss,
 * enable the FPU, run main. Not part of the firmware package. */
#include <stdint.h>
extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
int main(void);
void reset_handler(void);
static void fault_handler(void) { for (;;) {} }
__attribute__((section(".vectors"), used)) static const void *vectors[16] = {
  &_estack, (void *)reset_handler, (void *)fault_handler, (void *)fault_handler,
  (void *)fault_handler, (void *)fault_handler, (void *)fault_handler, 0, 0, 0, 0,
  (void *)fault_handler, (void *)fault_handler, 0, (void *)fault_handler, (void *)fault_handler };
void reset_handler(void) {
  uint32_t *s = &_sidata, *d = &_sdata;
  while (d < &_edata) *d++ = *s++;
  for (d = &_sbss; d < &_ebss;) *d++ = 0;
  *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20); /* CPACR: enable CP10/CP11 (FPU) */
  __asm volatile("dsb\n isb");
  main();
  for (;;) {}
}
