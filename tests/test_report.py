"""HTML reports: self-contained, and they render in a real browser."""

import subprocess
import sys

from browser import render_in_chromium

from stableplace.html_report import HtmlReport


def test_a_report_embeds_its_images_and_escapes_text(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    image = tmp_path / "dot.png"
    plt.figure(figsize=(1, 1))
    plt.plot([0, 1], [0, 1])
    plt.savefig(image)
    plt.close()
    report = HtmlReport("a <report>")
    report.section("Numbers", "numbers").table(["a", "b"], [[1, "<2>"]]).figure(image, "line")
    path = report.write(tmp_path / "r.html")
    text = path.read_text()
    assert "data:image/png;base64," in text and "dot.png" not in text
    assert "&lt;report&gt;" in text and "&lt;2&gt;" in text
    seen = render_in_chromium(path, tmp_path)
    assert seen == {"images": [True], "sections": ["numbers"], "title": "a <report>"}


def test_predict_report_renders_in_chromium(weights_folder, solids, tmp_path):
    mesh = tmp_path / "box.obj"
    solids["box"].mesh.export(mesh)
    report = tmp_path / "predict.html"
    result = subprocess.run([sys.executable, "-m", "stableplace", "predict", str(mesh),
                             "--weights", str(weights_folder), "--noises", "16",
                             "--threshold", "0", "--verify", "--report", str(report)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    seen = render_in_chromium(report, tmp_path)
    assert seen["sections"] == ["observation", "placements", "timings"]
    assert len(seen["images"]) >= 2 and all(seen["images"])
