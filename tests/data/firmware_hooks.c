/* Simulated board for the firmware example under QEMU (tests/test_firmware.py): each motor is an
 * inertia with viscous friction driven by the command, integrated between samples; encoders are
 * its quantised angle. Output and exit through semihosting. Scenario macros: NAN_AT (a NaN demand
 * at that sample), BURN_AT (a sample that takes longer than the period), SAMPLES (when to stop). */
#include <stdint.h>

#include "sprinta_controllers.h"

#define N SPRINTA_N_MOTORS
#ifndef SAMPLES
#define SAMPLES 300u
#endif

/* about the eq. 96 average inertia of each motor (the controller's own model), no coupling */
static const float inertia[N] = {1.1f, 0.48f, 0.008f};
static const float limit[N] = {(float)SPRINTA_TORQUE_LIMIT_Q1, (float)SPRINTA_TORQUE_LIMIT_Q2, (float)SPRINTA_TORQUE_LIMIT_Q3};
static float pos[N] = {0.1f, -0.2f, 0.3f}, vel[N];
static int last_command[N];
static int max_command;
static float first_error = -1.0f, last_error;

#if defined(__riscv)
static int semihost(int op, const void *arg)
{
  register int a0 __asm__("a0") = op;
  register const void *a1 __asm__("a1") = arg;
  __asm volatile(".option push\n .balign 16\n .option norvc\n slli x0, x0, 0x1f\n ebreak\n srai x0, x0, 7\n .option pop"
                 : "+r"(a0) : "r"(a1) : "memory");
  return a0;
}
#else
static int semihost(int op, const void *arg)
{
  register int r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}
#endif

static void put(const char *s) { semihost(0x04, s); }

static void put_i(long v)
{
  char buf[24];
  int i = 23;
  int neg = v < 0;
  unsigned long u = neg ? (unsigned long)(-v) : (unsigned long)v;
  buf[i] = '\0';
  do {
    buf[--i] = (char)('0' + u % 10u);
    u /= 10u;
  } while (u != 0u);
  if (neg) {
    buf[--i] = '-';
  }
  put(&buf[i]);
}

static void finish(void) { semihost(0x18, (const void *)0x20026); }

static long to_counts(float rad)
{
  float c = rad * (float)SPRINTA_COUNTS_PER_REV / 6.2831853f;
  return (long)(c >= 0.0f ? c + 0.5f : c - 0.5f);
}

void sprinta_read_encoders(long counts[N])
{
  int i;
  for (i = 0; i < N; ++i) {
    counts[i] = to_counts(pos[i]);
  }
}

void sprinta_write_command(const int command[N])
{
  int i, j;
  const float dt = 0.0015f / 20.0f;
  for (i = 0; i < N; ++i) {
    last_command[i] = command[i];
    if (command[i] > max_command || -command[i] > max_command) {
      max_command = command[i] > 0 ? command[i] : -command[i];
    }
  }
  for (j = 0; j < 20; ++j) {
    for (i = 0; i < N; ++i) {
      float tau = (float)last_command[i] / (float)SPRINTA_COMMAND_FULL_SCALE * limit[i];
      vel[i] += dt * (tau - 0.5f * vel[i]) / inertia[i];
      pos[i] += dt * vel[i];
    }
  }
}

/* a step of 0.05 rad on every motor, reached along a cosine ramp over 150 samples */
void sprinta_demand(uint32_t k, const float q0[N], float q_d[N], float qd_d[N], float qdd_d[N])
{
  int i;
  float s = k < 150u ? 0.5f - 0.5f * __builtin_cosf(3.14159265f * (float)k / 150.0f) : 1.0f;
  for (i = 0; i < N; ++i) {
    q_d[i] = q0[i] + 0.05f * s;
    qd_d[i] = 0.0f;
    qdd_d[i] = 0.0f;
  }
#ifdef NAN_AT
  if (k == NAN_AT) {
    q_d[0] = __builtin_nanf("");
  }
#endif
  {
    float e = 0.0f;
    for (i = 0; i < N; ++i) {
      float d = q_d[i] - pos[i];
      e += d < 0.0f ? -d : d;
    }
    if (first_error < 0.0f && k == 150u) {
      first_error = e;
    }
    last_error = e;
  }
}

void sprinta_fault_stop(int reason, uint32_t k)
{
  int i, nonzero = 0;
  for (i = 0; i < N; ++i) {
    nonzero |= last_command[i] != 0;
  }
  put("fault ");
  put_i(reason);
  put(" at ");
  put_i((long)k);
  put(nonzero ? " command nonzero\n" : " command zero\n");
  finish();
}

int sprinta_after_sample(uint32_t k, const float tau[N], int status)
{
  (void)tau;
  (void)status;
#ifdef BURN_AT
  if (k == BURN_AT) {
    volatile uint32_t n;
    for (n = 0; n < 1000000u; ++n) {
    }
  }
#endif
  if (k + 1u == SAMPLES) {
    put("samples ");
    put_i((long)(k + 1u));
    put(" error_at_150_urad ");
    put_i((long)(first_error * 1e6f));
    put(" error_end_urad ");
    put_i((long)(last_error * 1e6f));
    put(" max_command ");
    put_i(max_command);
    put("\n");
    finish();
    return 1;
  }
  return 0;
}
