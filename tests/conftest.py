"""Shared test setup: headless pygame, one math-library thread.

The networks and matrices of the tests are small: a second torch/BLAS thread only adds
synchronisation (several times slower on a busy 2-core machine). One thread is also what the
study workers use (``cartpole_lab.study.worker.limit_threads``), and subprocesses the tests start
inherit it. Set before any test module imports torch or numpy's BLAS; a value given in the
environment wins.
"""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
