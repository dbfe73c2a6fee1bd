@ Hand-countable kernels in the Armv6-M instruction set (so they run on the Cortex-M0 and the M3),
@ and one of the M3's multiplies, for tests/test_cycles.py: each is called from run_kernels with r0
@ pointing to 16 words of RAM.
  .syntax unified
  .thumb
  .text

  .global v6_alu
  .type v6_alu, %function
  .align 2
v6_alu:
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  adds r1, r1, #1
  bx lr
  .size v6_alu, .-v6_alu

  .global v6_loads
  .type v6_loads, %function
  .align 2
v6_loads:
  ldr r1, [r0]
  ldr r2, [r0, #4]
  str r1, [r0, #8]
  adds r2, r2, #1
  str r2, [r0, #12]
  bx lr
  .size v6_loads, .-v6_loads

  .global v6_mul
  .type v6_mul, %function
  .align 2
v6_mul:
  movs r1, #3
  movs r2, #5
  muls r1, r2, r1
  muls r1, r2, r1
  bx lr
  .size v6_mul, .-v6_mul

  .global v6_loop
  .type v6_loop, %function
  .align 2
v6_loop:
  movs r1, #5
1:
  subs r1, r1, #1
  bne 1b
  bx lr
  .size v6_loop, .-v6_loop

  .global v6_call
  .type v6_call, %function
  .align 2
v6_call:
  push {r4, lr}
  bl v6_leaf
  pop {r4, pc}
  .size v6_call, .-v6_call

  .type v6_leaf, %function
  .align 2
v6_leaf:
  bx lr
  .size v6_leaf, .-v6_leaf

#if defined(__ARM_ARCH_7M__)
  .global v7_mul
  .type v7_mul, %function
  .align 2
v7_mul:
  movs r2, #3
  movs r3, #5
  mla r1, r2, r3, r1
  umull r0, r1, r2, r3
  umlal r0, r1, r2, r3
  bx lr
  .size v7_mul, .-v7_mul
#endif

  .global run_kernels
  .type run_kernels, %function
  .align 2
run_kernels:
  push {r4, r5, lr}
  ldr r4, =buffer
  mov r0, r4
  bl v6_alu
  mov r0, r4
  bl v6_loads
  mov r0, r4
  bl v6_mul
  mov r0, r4
  bl v6_loop
  mov r0, r4
  bl v6_call
#if defined(__ARM_ARCH_7M__)
  mov r0, r4 @ 16 bits: v6_call's return lands on it, not on a 32-bit bl that may straddle a word
  bl v7_mul
#endif
  pop {r4, r5, pc}
  .size run_kernels, .-run_kernels

  .bss
  .align 2
buffer:
  .space 64
