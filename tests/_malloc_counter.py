"""An LD_PRELOAD shim that counts malloc calls (the no-allocation tests of the compiled core:
tests/test_compiled_model.py and tests/test_engines.py). Pinocchio's and Eigen's calls are
counted too; a probe process reads the count through ``mobman_malloc_count()``."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

#: A C compiler, or None (the tests that need the shim skip without one).
CC = shutil.which("cc") or shutil.which("gcc")

MALLOC_COUNTER = r"""
#define _GNU_SOURCE
#include <stddef.h>
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);
static long count;
void *malloc(size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_realloc(p, n); }
int posix_memalign(void **p, size_t a, size_t n) {
  __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); *p = __libc_memalign(a, n); return *p ? 0 : 12; }
void *aligned_alloc(size_t a, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_memalign(a, n); }
void *memalign(size_t a, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_memalign(a, n); }
long mobman_malloc_count(void) { return __atomic_load_n(&count, __ATOMIC_RELAXED); }
"""


def build(folder: Path) -> Path:
    """Compiles the shim in ``folder``; returns the shared library's path (for LD_PRELOAD)."""
    assert CC is not None, "no C compiler"
    src = folder / "count_malloc.c"
    src.write_text(MALLOC_COUNTER)
    lib = folder / "libcount_malloc.so"
    subprocess.run([CC, "-O2", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
    return lib
