@ Kernels whose Cortex-M4 cycles are counted by hand in tests/test_cycles.py (TRM DDI 0439B,
@ tables 3-1 and 7-1, with the refill P of modelgen.verify.cycles). Each is called from
@ run_kernels by a bl followed by a 16-bit nop, so every return lands on a 16-bit target.
    .syntax unified
    .cpu cortex-m4
    .fpu fpv4-sp-d16
    .thumb

    .bss
    .align 2
buffer: .space 16

    .text
    .align 2
    .global run_kernels
    .type run_kernels, %function
    .thumb_func
run_kernels:
    push {r4, lr}
    bl k_alu
    nop
    bl k_fpu
    nop
    bl k_loads
    nop
    bl k_loop
    nop
    bl k_stack
    nop
    bl k_split_target
    nop
    pop {r4, pc}
    .size run_kernels, .-run_kernels

    .align 2
    .type k_alu, %function
    .thumb_func
k_alu:
    .rept 10
    adds r0, r0, #1
    .endr
    bx lr
    .size k_alu, .-k_alu

    .align 2
    .type k_fpu, %function
    .thumb_func
k_fpu:
    vmov.f32 s0, #1.0
    vmov.f32 s1, #2.0
    vadd.f32 s2, s0, s1
    vadd.f32 s3, s2, s1
    vmul.f32 s4, s3, s2
    vmla.f32 s4, s0, s1
    vfma.f32 s4, s0, s1
    vdiv.f32 s5, s4, s1
    vsqrt.f32 s6, s5
    bx lr
    .size k_fpu, .-k_fpu

    .align 2
    .type k_loads, %function
    .thumb_func
k_loads:
    ldr r0, =buffer
    ldr r1, [r0]
    ldr r2, [r0, #4]
    adds r3, r1, r2
    str r3, [r0, #8]
    vldr s0, [r0]
    vstr s0, [r0, #12]
    bx lr
    .ltorg
    .size k_loads, .-k_loads

    .align 2
    .type k_loop, %function
    .thumb_func
k_loop:
    movs r0, #5
1:  subs r0, r0, #1
    bne 1b
    bx lr
    .size k_loop, .-k_loop

    .align 2
    .type k_stack, %function
    .thumb_func
k_stack:
    push {r4, r5, r6, r7, lr}
    vpush {d8-d9}
    vpop {d8-d9}
    pop {r4, r5, r6, r7, pc}
    .size k_stack, .-k_stack

    .align 2
    .type k_split_target, %function
    .thumb_func
k_split_target:
    b.w 2f
    nop
    nop
    nop
2:  add.w r0, r0, #1
    bx lr
    .size k_split_target, .-k_split_target
