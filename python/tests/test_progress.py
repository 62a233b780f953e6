"""loomcap.progress: the one progress reporter the studies share."""

import pytest

from loomcap.progress import reporter


def test_a_callable_gets_every_call_unchanged():
    calls = []
    with reporter(lambda *args: calls.append(args), 2, unit="test", description="study") as report:
        report(1, 2, "A test 1")
        report(2, 2, "A test 2")
    assert calls == [(1, 2, "A test 1"), (2, 2, "A test 2")]


@pytest.mark.parametrize("progress", [None, False])
def test_nothing_is_reported_without_progress(progress, capsys):
    with reporter(progress, 1, unit="test", description="study") as report:
        report(1, 1, "A test 1")
    assert capsys.readouterr() == ("", "")


def test_the_bar_counts_done_and_closes_on_an_error(capsys):
    with pytest.raises(RuntimeError):
        with reporter(True, 4, unit="test", description="study") as report:
            report(1, 4, "A test 1")
            report(3, 4, "A test 3")  # a caller may skip ahead (a study of several parts)
            raise RuntimeError("stop")
    err = capsys.readouterr().err
    assert "study" in err and "3/4" in err and "A test 3" in err
