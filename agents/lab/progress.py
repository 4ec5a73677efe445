"""Progress bars (tqdm, imported lazily) and their do-nothing stand-in."""

from __future__ import annotations


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "seed"):
    """A tqdm bar (imported lazily) or a do-nothing stand-in."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit)


__all__ = ["progress_bar"]
