"""Frame selections for the post-processing commands (``emps surface``,
``emps render``): ``"0,10,-1"``, ``"0:40:5"`` (Python slices, stop excluded),
``"all"``; negative indices count from the last frame."""

from __future__ import annotations


def _range_text(n_frames: int, path) -> str:
    where = f"{path} has" if path is not None else "the run has"
    if n_frames == 0:
        return f"{where} no frames"
    return f"{where} {n_frames} frames, valid frames are 0 to {n_frames - 1} (or -{n_frames} to -1 from the end)"


def _index(text: str, n_frames: int, path, allow_end: bool = False) -> int:
    try:
        k = int(text)
    except ValueError:
        raise ValueError(
            f"frame {text!r} is not an integer (use e.g. 0,10,-1 or 0:40:5)"
        ) from None
    top = n_frames if allow_end else n_frames - 1
    if not -n_frames <= k <= top:
        raise ValueError(f"frame {k} is out of range: {_range_text(n_frames, path)}")
    return k + n_frames if k < 0 else k


def parse_frames(spec: str | None, n_frames: int, path=None) -> list[int]:
    """Frame indices (0 .. n_frames - 1, in the given order, repeats removed)
    from ``spec``; ``None`` or ``"all"`` is every frame. Raises ValueError,
    naming the value and the valid range, for an index out of range."""
    if n_frames == 0:
        raise ValueError(_range_text(0, path))
    if spec is None or spec.strip().lower() == "all":
        return list(range(n_frames))
    out: list[int] = []
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        if ":" in item:
            parts = item.split(":")
            if len(parts) > 3:
                raise ValueError(f"frame range {item!r} has more than start:stop:step")
            start = _index(parts[0], n_frames, path) if parts[0] else 0
            stop = (
                _index(parts[1], n_frames, path, allow_end=True)
                if parts[1]
                else n_frames
            )
            step = 1
            if len(parts) == 3 and parts[2]:
                try:
                    step = int(parts[2])
                except ValueError:
                    raise ValueError(
                        f"frame step {parts[2]!r} is not an integer"
                    ) from None
                if step <= 0:
                    raise ValueError(f"frame step must be positive, got {step}")
            picked = list(range(start, stop, step))
            if not picked:
                raise ValueError(
                    f"frame range {item!r} selects no frame: {_range_text(n_frames, path)}"
                )
            out += picked
        else:
            out.append(_index(item, n_frames, path))
    if not out:
        raise ValueError(f"no frames selected by {spec!r}")
    return list(dict.fromkeys(out))


def check_frames(frames, n_frames: int, path=None) -> list[int]:
    """Check a list of frame indices against ``n_frames`` (negative from the
    end); returns them as non-negative ints or raises ValueError."""
    if n_frames == 0:
        raise ValueError(_range_text(0, path))
    return [_index(str(int(k)), n_frames, path) for k in frames]
