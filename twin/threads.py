"""One BLAS thread for the twin's numerics.

The twin's arrays are small (a 128×128 B-mode frame, 6×6 Jacobians, 32×128 interpolation matrices): a
multi-threaded BLAS only adds hand-over costs there, and on a loaded machine its spinning threads compete with the
episode itself. Measured on the 2-core development machine with three other jobs running (``_label_image`` of a
task-2 frame, 30 calls, ``python -m line_profiler`` style): 21.7 ms per call with numpy's default OpenBLAS
threads, 8.6 ms with one; one product (``interp @ depth``, 128×32 by 32×128) took 10.6 ms of it. Results are
bit-identical either way (the golden episodes pass with ``OPENBLAS_NUM_THREADS=1``). Torch's own threads (OpenMP,
``torch.set_num_threads``) are left alone.

:func:`single_blas_thread` is called once per process when the first :class:`twin.world.ScannerWorld` is made, so
every verb that runs episodes gets it; a library user who wants BLAS threads for other work in the same process
can raise the limit again with ``threadpoolctl.threadpool_limits``.
"""

from __future__ import annotations

_LIMITED = False


def single_blas_thread() -> None:
    """Limit every loaded BLAS library (numpy's and scipy's OpenBLAS) to one thread, once per process."""
    global _LIMITED
    if _LIMITED:
        return
    import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS, loaded now so that the limit covers it too)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    _LIMITED = True
