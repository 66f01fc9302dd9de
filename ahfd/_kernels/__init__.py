"""Compiled (numba) kernels for AHFD's per-keypoint and per-pixel work, one module per stage.

- :mod:`.describe`: orientation and descriptor, keypoint by keypoint (``describe_keypoints``);
- :mod:`.hessian`: the box-filter Hessian (``integral_u32``, ``hessian_layer``) and its
  3x3x3 maxima with their quadratic fit (``layer_extrema``);
- :mod:`.corners`: the corner branch's Harris response (``harris_response``);
- :mod:`.detect`: the duplicate pairs, D_t (``duplicate_losers``).
- :mod:`.match`: guided matching's neighbours of a predicted position and their best
  descriptor (``near_candidates``, ``best_candidate``).

Each stage imports its kernels when it first runs, so a process loads those it
calls and no others; importing any of them starts numba (:mod:`.jit`). This
package imports nothing itself.

As array operations these were chains of large temporaries that leave the
cache and, on several threads, queue for the GIL between numpy calls. Here each
keypoint or row is finished while its data is in registers or cache, and the
kernels release the GIL (``nogil``), so the pool's threads run them side by
side. The arithmetic follows the code they replaced operation for operation in
float32, so the features are those of the array code to float rounding
(``tests/ahfd/test_kernels.py``).

Compiled code is cached beside each module (``cache=True``): the first run
after an install compiles it. numba checks only a kernel's own source file to
decide whether its cache is stale, so the helpers a kernel inlines live in its
module.
"""
