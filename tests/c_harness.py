"""A C driver for a generated package, written from its manifest: calls every function on states
read from a file and writes the outputs, and checks reentrancy with two threads."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

HARNESS = r"""
#define _POSIX_C_SOURCE 200112L
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "{prefix}.h"

#define N_IN {n_in}
#define N_OUT {n_out}
static double *g_in;
static long g_count;

/* evaluate every function (double then float) for state k; outputs appended to out[] */
static int eval_state(long k, double *out)
{{
  const double *x = g_in + k * N_IN;
  int pos = 0, status = 0;
{calls}
  return status;
}}

struct job {{ long start, step; double *out; int failed; }};

static void *worker(void *arg)
{{
  struct job *j = (struct job *)arg;
  double buf[N_OUT];
  long rep, k;
  for (rep = 0; rep < 20; ++rep) {{
    for (k = j->start; k < g_count; k += j->step) {{
      eval_state(k, buf);
      if (memcmp(buf, j->out + k * N_OUT, sizeof buf) != 0) j->failed = 1;
    }}
  }}
  return NULL;
}}

int main(int argc, char **argv)
{{
  FILE *f = fopen(argv[1], "rb");
  long k;
  double *seq;
  if (!f) return 3;
  fseek(f, 0, SEEK_END);
  g_count = ftell(f) / (long)(sizeof(double) * N_IN);
  rewind(f);
  g_in = malloc(sizeof(double) * (size_t)(N_IN * g_count));
  seq = malloc(sizeof(double) * (size_t)(N_OUT * g_count));
  if (fread(g_in, sizeof(double), (size_t)(N_IN * g_count), f) != (size_t)(N_IN * g_count)) return 4;
  fclose(f);
  for (k = 0; k < g_count; ++k) eval_state(k, seq + k * N_OUT);
  if (argc > 3 && strcmp(argv[3], "threads") == 0) {{
    /* two callers, interleaved in time and over the states, each checking its results
       against the sequential ones */
    pthread_t a, b;
    struct job ja = {{0, 1, seq, 0}}, jb = {{1, 2, seq, 0}};
    pthread_create(&a, NULL, worker, &ja);
    pthread_create(&b, NULL, worker, &jb);
    pthread_join(a, NULL);
    pthread_join(b, NULL);
    if (ja.failed || jb.failed) {{ fprintf(stderr, "reentrancy: results differ\n"); return 5; }}
  }}
  f = fopen(argv[2], "wb");
  fwrite(seq, sizeof(double), (size_t)(N_OUT * g_count), f);
  fclose(f);
  free(g_in);
  free(seq);
  return 0;
}}
"""


def layout(manifest: dict):
    """Input slots per state (q, qd, qdd, tau) and the output count of one evaluation of everything."""
    n = manifest["functions"][0]["inputs"][0]["size"]
    slots = {"q": 0, "qd": n, "qdd": 2 * n, "tau": 3 * n}
    n_out = 2 * sum(p["size"] for f in manifest["functions"] for p in f["outputs"])
    return n, slots, 4 * n, n_out


def write_harness(folder: Path, path: Path) -> tuple[int, int]:
    manifest = json.loads((folder / "manifest.json").read_text())
    prefix = manifest["robot"]
    n, slots, n_in, n_out = layout(manifest)
    lines = []
    for f in manifest["functions"]:
        for _prec, real, suffix in (("double", "double", ""), ("float", "float", "_f32")):
            lines.append("  {")
            args = []
            for p in f["inputs"]:
                lines.append(f"    {real} in_{p['name']}[{p['size']}];")
                args.append(f"in_{p['name']}")
            for p in f["outputs"]:
                lines.append(f"    {real} out_{p['name']}[{p['size']}];")
                args.append(f"out_{p['name']}")
            lines.append("    int i;")
            for p in f["inputs"]:
                lines.append(
                    f"    for (i = 0; i < {p['size']}; ++i) in_{p['name']}[i] = ({real})x[{slots[p['name']]} + i];"
                )
            lines.append(f"    status |= {f['name']}{suffix}({', '.join(args)});")
            for p in f["outputs"]:
                lines.append(f"    for (i = 0; i < {p['size']}; ++i) out[pos++] = (double)out_{p['name']}[i];")
            lines.append("  }")
    path.write_text(HARNESS.format(prefix=prefix, n_in=n_in, n_out=n_out, calls="\n".join(lines)))
    return n_in, n_out


def build(folder: Path, work: Path, flags: list[str]) -> Path:
    src = work / "harness.c"
    write_harness(folder, src)
    exe = work / ("harness" + ("_san" if any("sanitize" in x for x in flags) else ""))
    sources = [str(p) for p in sorted(folder.glob("*.c")) if p.name != "bench_main.c"]
    cmd = ["gcc", "-std=c99", "-g", *flags, f"-I{folder}", str(src), *sources, "-o", str(exe), "-lm", "-pthread"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def run(exe: Path, states: np.ndarray, work: Path, n_out: int, mode: str = "", wrapper=()) -> np.ndarray:
    inp, out = work / "states.bin", work / f"out_{exe.name}.bin"
    np.ascontiguousarray(states, dtype=np.float64).tofile(inp)
    proc = subprocess.run([*wrapper, str(exe), str(inp), str(out), mode], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise AssertionError(f"{exe.name} {mode} failed ({proc.returncode}): {proc.stderr[-3000:]}")
    return np.fromfile(out, dtype=np.float64).reshape(len(states), n_out), proc.stderr
