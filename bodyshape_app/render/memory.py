"""What a render needs in memory, checked before VTK starts (its out-of-memory aborts the process)."""

from __future__ import annotations

from ..core.errors import BodyShapeError

#: What a render costs at its peak, bytes: the scene (imports, model,
#: meshes), each pixel of the window, and, when tiled, each pixel of the
#: image (the tiles' copy, the crop, the PNG encoder). Upper bounds of
#: ``benchmarks/bench_render_memory.py``'s figures (430 MiB; 64; 10-20).
RENDER_BASE_BYTES = 450 << 20
WINDOW_BYTES_PER_PIXEL = 64
TILED_BYTES_PER_PIXEL = 20


def available_memory() -> int | None:
    """Bytes this process may still allocate: the lesser of the address-space
    limit's headroom and the machine's available memory (None: unknown)."""
    import resource

    limits = []
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        try:
            with open("/proc/self/statm") as fh:
                used = int(fh.read().split()[0]) * resource.getpagesize()
        except (OSError, ValueError, IndexError):
            used = 0
        limits.append(soft - used)
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    return min(limits) if limits else None


def check_render_memory(size: tuple[int, int], window: list[int]) -> None:
    """Refuse, in one line, an image this process has not the memory to draw.

    VTK's out-of-memory is a C++ ``std::bad_alloc`` that aborts the process
    (no Python exception to catch), so the check comes before VTK starts.

    Raises
    ------
    BodyShapeError
    """
    need = RENDER_BASE_BYTES + window[0] * window[1] * WINDOW_BYTES_PER_PIXEL
    if list(window) != list(size):
        need += size[0] * size[1] * TILED_BYTES_PER_PIXEL
    have = available_memory()
    if have is not None and need > have:
        raise BodyShapeError(
            f"--size {size[0]}x{size[1]} needs about {need / 2**30:.1f} GiB to draw and "
            f"{max(have, 0) / 2**30:.1f} GiB is available; choose a smaller --size")
