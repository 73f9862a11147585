#!/usr/bin/python3
"""report.html in a real browser (headless Chromium, Debian's chromium): `deltavol run --outputs
html` on a generated dented part; a harness page loads the report in an iframe and records the
rendered text and whether every image decoded; the test checks them against report.json.
usage: report_html_test.py DELTAVOL CHROMIUM TMP"""
import html
import json
import os
import re
import shutil
import subprocess
import sys

deltavol, chromium, tmp = sys.argv[1], sys.argv[2], sys.argv[3]
case = os.path.join(tmp, "report-html")
shutil.rmtree(case, ignore_errors=True)
subprocess.run([deltavol, "synth", "--part", "cylinder", "--size-mm", "30", "--max-edge-mm",
                "0.8", "--spacing-mm", "0.3", "--dents", "2", "--seed", "8", "--out", case],
               check=True, capture_output=True)
out = os.path.join(case, "result")
subprocess.run([deltavol, "run", "--outputs", "html", "--density-g-cm3", "7.9", "--mesh",
                os.path.join(case, "ref.stl"), "--scan", os.path.join(case, "scan.ply"), "--out",
                out], check=True, capture_output=True)
report = json.load(open(os.path.join(out, "report.json")))
harness = os.path.join(out, "harness.html")
with open(harness, "w") as f:
    f.write("""<!DOCTYPE html><html><body>
<iframe id="f" src="report.html" width="1000" height="900"></iframe><pre id="result"></pre>
<script>
document.getElementById('f').onload = () => {
  const d = document.getElementById('f').contentDocument;
  const imgs = Array.from(d.images);
  document.getElementById('result').textContent = JSON.stringify({
    text: d.body.innerText, svg: d.querySelectorAll('svg rect').length,
    images: imgs.length, loaded: imgs.filter(i => i.complete && i.naturalWidth > 0).length,
    external: Array.from(d.querySelectorAll('[src],[href]')).filter(
        e => !(e.getAttribute('src') || '').startsWith('data:')).length});
};
</script></body></html>""")
dom = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                      "--allow-file-access-from-files", "--virtual-time-budget=15000",
                      "--dump-dom", "file://" + harness],
                     capture_output=True, text=True, timeout=120).stdout
m = re.search(r'<pre id="result">(.*?)</pre>', dom, re.S)
if not m or not m.group(1).strip():
    print("report.html in Chromium: the harness recorded nothing; DOM:\n" + dom[:2000])
    sys.exit(1)
seen = json.loads(html.unescape(m.group(1)))
text = seen["text"]
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


regions = report["regions"]
check(len(regions) == 2, f"{len(regions)} regions (the case has 2 dents)")
check("Delta volume report" in text, "the title is rendered")
check(f"{report['total_volume_mm3']:.3f} mm³" in text, "the total volume as in report.json")
check(f"± {report['total_volume_uncertainty_mm3']['total']:.3f} mm³" in text,
      "the total uncertainty as in report.json")
check(f"{report['total_mass_g']:.3f} g" in text and "Mass at 7.9 g/cm³" in text,
      "the mass at the given density")
for g in regions:
    check(f"region-{g['id']}" in text and f"{g['volume_mm3']:.3f}" in text,
          f"region-{g['id']} and its volume")
for w in report["warnings"]:
    check(w in text, f"warning shown: {w[:60]}")
for section in ["Summary", "Regions", "Pictures", "Deviation of the scan", "Registration",
                "Warnings"]:
    check(section in text, f"section {section}")
check(seen["images"] == 1 + 2 * len(regions), f"{seen['images']} pictures (part + 2 per region)")
check(seen["loaded"] == seen["images"], f"{seen['loaded']} of {seen['images']} pictures decoded")
check(seen["svg"] == 40, f"{seen['svg']} histogram bars")
check(seen["external"] == 0, f"{seen['external']} references outside the file")
for name in ["part.png"] + [f"{k}-{g['id']}.png" for g in regions for k in ("region", "section")]:
    check(name in report["outputs"] and os.path.isfile(os.path.join(out, name)), f"{name} written")
if failures:
    print("report.html in Chromium:\n  " + "\n  ".join(failures))
    sys.exit(1)
print(f"report.html in Chromium: {seen['images']} pictures decoded, {len(regions)} regions, "
      f"{len(report['warnings'])} warnings shown")
