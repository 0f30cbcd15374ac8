"""Report the browser test's timings at the end of the pytest run (before its last line)."""
import pytest

TIMINGS: dict = {}  # what the browser test measured: name -> seconds, or notebook -> dict


@pytest.fixture(scope="session")
def browser_timings():
    return TIMINGS


def pytest_terminal_summary(terminalreporter):
    if not TIMINGS:
        return
    terminalreporter.section("browser test timings")
    for name, value in TIMINGS.items():
        if isinstance(value, dict):
            terminalreporter.write_line(
                f"{name}: " + ", ".join(f"{k} {v:.1f} s" for k, v in value.items()))
        else:
            terminalreporter.write_line(f"{name}: {value:.1f} s")

