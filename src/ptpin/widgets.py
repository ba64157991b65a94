"""Explore a parameter's effect in a notebook: live sliders, or a static sweep headless.

:func:`explore` takes a drawing function and the values each parameter may
take. In Jupyter with ``ipywidgets`` it shows one slider per parameter and
redraws as they move. Run headless (no ``ipywidgets``, or the environment
variable ``PTPIN_HEADLESS`` set, as ``notebooks/execute.py`` and the test
suite do), it draws a static sweep instead: one panel per parameter, one
curve per value, the other parameters at their default, so that a notebook
stored or rendered without a kernel still shows the effect.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from .errors import ConfigurationError

__all__ = ["explore", "headless"]


def headless() -> bool:
    """True when no live widget can be shown (``PTPIN_HEADLESS`` set, or no ipywidgets)."""
    if os.environ.get("PTPIN_HEADLESS", "").strip() not in ("", "0"):
        return True
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return True
    return False


def _check(values: dict[str, Sequence[Any]], defaults: dict[str, Any]) -> dict[str, Any]:
    if not values:
        raise ConfigurationError("explore needs at least one parameter with its values")
    chosen = {}
    for name, options in values.items():
        if len(options) < 2:
            raise ConfigurationError(
                f"parameter {name!r} needs >= 2 values to explore, got {list(options)}"
            )
        default = defaults.get(name, options[len(options) // 2])
        if default not in options:
            raise ConfigurationError(
                f"default of {name!r} must be one of its values {list(options)}, got {default!r}"
            )
        chosen[name] = default
    return chosen


def explore(
    draw: Callable[..., None],
    values: dict[str, Sequence[Any]],
    *,
    defaults: dict[str, Any] | None = None,
    live: bool | None = None,
    figsize: tuple[float, float] = (5.0, 3.2),
) -> Any:
    """Show how ``draw``'s picture changes with each parameter.

    Args:
        draw: ``draw(ax, label, **params)`` draws one curve on the matplotlib
            axes ``ax`` for one choice of every parameter, labelled ``label``.
        values: For each parameter (a keyword of ``draw``), the values offered.
        defaults: The value each parameter takes while another one is swept
            (default: the middle of its values).
        live: Force sliders (``True``) or the static sweep (``False``);
            default: sliders unless :func:`headless`.
        figsize: Size of one panel [inch].

    Returns:
        The ipywidgets widget (live) or the matplotlib figure (static sweep).

    Raises:
        ConfigurationError: No parameter, fewer than two values, or a default
            outside its values.
    """
    chosen = _check(values, defaults or {})
    if live is None:
        live = not headless()
    return (
        _sliders(draw, values, chosen, figsize) if live else _sweep(draw, values, chosen, figsize)
    )


def _sweep(draw, values, chosen, figsize) -> Any:
    from matplotlib.figure import Figure

    # a bare Figure, not pyplot's: the notebook shows it once, as the cell's value
    n = len(values)
    fig = Figure(figsize=(figsize[0] * n, figsize[1]), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)
    for ax, (name, options) in zip(axes[0], values.items()):
        for value in options:
            draw(ax, f"{name} = {value:g}", **{**chosen, name: value})
        others = ", ".join(f"{k} = {v:g}" for k, v in chosen.items() if k != name)
        ax.set_title(f"sweep of {name}" + (f" ({others})" if others else ""), fontsize=9)
        ax.legend(fontsize=8)
    return fig


def _sliders(draw, values, chosen, figsize) -> Any:
    import ipywidgets as widgets
    import matplotlib.pyplot as plt

    sliders = {
        name: widgets.SelectionSlider(options=list(options), value=chosen[name], description=name)
        for name, options in values.items()
    }
    out = widgets.Output()

    def redraw(_change: Any = None) -> None:
        params = {name: s.value for name, s in sliders.items()}
        with out:
            out.clear_output(wait=True)
            _fig, ax = plt.subplots(figsize=figsize, layout="constrained")
            label = ", ".join(f"{k} = {v:g}" for k, v in params.items())
            draw(ax, label, **params)
            ax.legend(fontsize=8)
            plt.show()

    for s in sliders.values():
        s.observe(redraw, names="value")
    redraw()
    return widgets.VBox([*sliders.values(), out])
