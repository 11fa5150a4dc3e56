import io

from armnet.progress import progress


def test_progress_passes_items_through_and_reports_the_count():
    out = io.StringIO()
    assert list(progress(range(5), label="work", stream=out)) == [0, 1, 2, 3, 4]
    last = out.getvalue().strip().splitlines()[-1]
    assert last.startswith("work [") and "5/5" in last and "#" * 30 in last


def test_progress_without_a_length():
    out = io.StringIO()
    assert sum(progress((i for i in range(3)), stream=out)) == 3
    assert "3/?" in out.getvalue()
