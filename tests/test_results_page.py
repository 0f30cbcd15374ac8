"""The results page (benchmarks/results/README.md) is what benchmarks/results_page.py makes
of the result files, so no figure on it is typed by hand or left behind."""


def test_the_results_page_is_current(load_benchmark):
    assert load_benchmark("results_page").main(["--check"]) == 0, \
        "benchmarks/results/README.md is stale: run `python benchmarks/results_page.py`"


def test_a_stale_page_is_caught_and_every_named_result_has_its_section(load_benchmark, tmp_path,
                                                                       monkeypatch):
    module = load_benchmark("results_page")
    page = module.build_page()
    for title, name, _ in module.SECTIONS:
        if (module.RESULTS / name).exists():
            assert f"## {title}" in page
    stale = tmp_path / "README.md"
    stale.write_text(page.replace("| 2454 |", "| 2455 |", 1))
    monkeypatch.setattr(module, "PAGE", stale)
    monkeypatch.setattr(module, "ROOT", tmp_path)
    assert module.main(["--check"]) == 1
    stale.write_text(page)
    assert module.main(["--check"]) == 0
