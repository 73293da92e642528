"""Readable text tables of an ``EvalResult``."""

from __future__ import annotations

from models.eval.evaluate import EvalResult


def _fmt(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def format_summary(result: EvalResult) -> str:
    """A few aligned lines: AP figures, precision/recall at ``conf``, counting errors."""
    r = result
    rows = [
        ("AP @[IoU 0.50:0.95]", _fmt(r.ap)),
        ("AP50", _fmt(r.ap50)),
        ("AP75", _fmt(r.ap75)),
        (f"precision @ conf {r.conf:g}, IoU 0.5", f"{_fmt(r.precision)}  (TP {r.tp}, FP {r.fp})"),
        (f"recall    @ conf {r.conf:g}, IoU 0.5", f"{_fmt(r.recall)}  (FN {r.fn})"),
        ("F1", _fmt(r.f1)),
        ("count MAE / RMSE", f"{_fmt(r.count_mae)} / {_fmt(r.count_rmse)}"),
        ("count exact / mean signed error", f"{_fmt(r.count_exact)} / {_fmt(r.count_bias, 3)}"),
        ("images / gt (ignored) / detections", f"{r.images} / {r.gt} ({r.gt_ignored}) / {r.dt}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def format_per_image(result: EvalResult) -> str:
    """One line per image: true and predicted count, error, TP/FP/FN at ``conf`` and IoU 0.5."""
    names = [str(e.image_id) for e in result.per_image]
    width = max([len("image"), *map(len, names)])
    lines = [f"{'image':<{width}}  {'gt':>5} {'count':>5} {'error':>5} {'tp':>5} {'fp':>5} {'fn':>5}"]
    for name, e in zip(names, result.per_image, strict=True):
        lines.append(
            f"{name:<{width}}  {e.gt_count:>5} {e.dt_count:>5} {e.count_error:>+5} {e.tp:>5} {e.fp:>5} {e.fn:>5}"
        )
    return "\n".join(lines)
