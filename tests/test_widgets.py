"""ptpin.widgets: a static sweep headless, live sliders otherwise."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import pytest

import ptpin
from ptpin.widgets import explore, headless


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, ax, label, **params):
        self.calls.append(params)
        ax.plot([0, 1], [params["a"], params["b"]], label=label)


def test_static_sweep_varies_one_parameter_at_a_time():
    draw = Recorder()
    fig = explore(draw, {"a": [1.0, 2.0, 3.0], "b": [10.0, 20.0]}, defaults={"b": 10.0}, live=False)
    assert len(fig.axes) == 2
    # panel of a: b held at its default; panel of b: a at the middle of its values
    assert draw.calls == [
        {"a": 1.0, "b": 10.0},
        {"a": 2.0, "b": 10.0},
        {"a": 3.0, "b": 10.0},
        {"a": 2.0, "b": 10.0},
        {"a": 2.0, "b": 20.0},
    ]
    assert [len(ax.lines) for ax in fig.axes] == [3, 2]
    assert fig.axes[1].get_legend().get_texts()[1].get_text() == "b = 20"


def test_headless_follows_the_environment(monkeypatch):
    monkeypatch.setenv("PTPIN_HEADLESS", "1")
    assert headless()
    monkeypatch.setenv("PTPIN_HEADLESS", "0")
    pytest.importorskip("ipywidgets")
    assert not headless()


def test_live_sliders_redraw_with_the_chosen_values():
    pytest.importorskip("ipywidgets")
    draw = Recorder()
    box = explore(draw, {"a": [1.0, 2.0], "b": [5.0, 6.0]}, live=True)
    sliders = box.children[:2]
    assert [s.description for s in sliders] == ["a", "b"]
    assert draw.calls == [{"a": 2.0, "b": 6.0}]  # defaults: the middle (upper) value
    sliders[0].value = 1.0
    assert draw.calls[-1] == {"a": 1.0, "b": 6.0}


def test_bad_requests_are_refused():
    with pytest.raises(ptpin.ConfigurationError, match="at least one parameter"):
        explore(Recorder(), {}, live=False)
    with pytest.raises(ptpin.ConfigurationError, match=r"'a' needs >= 2 values.*\[1.0\]"):
        explore(Recorder(), {"a": [1.0]}, live=False)
    with pytest.raises(
        ValueError, match=r"default of 'a' must be one of its values \[1.0, 2.0\], got 5"
    ):
        explore(Recorder(), {"a": [1.0, 2.0]}, defaults={"a": 5}, live=False)
