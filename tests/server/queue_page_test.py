#!/usr/bin/python3
"""The daemon's queue page (deltavold --http-listen) in a real browser (headless Chromium):
a real deltavold with jobs in every state (SUCCEEDED with report.html, FAILED on a scan of
another part, RUNNING, QUEUED behind it, CANCELLED while queued); the page as Chromium renders
it shows each job's state, stage, labels and links; the links serve the outputs byte for byte;
the page is read-only (POST is refused) and fetches nothing.
usage: queue_page_test.py DELTAVOL DELTAVOLD CHROMIUM TMP [--screenshot PNG]"""
import html
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

deltavol, deltavold, chromium, tmp = sys.argv[1:5]
screenshot = sys.argv[sys.argv.index("--screenshot") + 1] if "--screenshot" in sys.argv else None
root = os.path.join(tmp, "queue-page")
shutil.rmtree(root, ignore_errors=True)
os.makedirs(root)
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


def synth(name, *args):
    d = os.path.join(root, name)
    subprocess.run([deltavol, "synth", "--out", d, *args], check=True, capture_output=True)
    return d


small = synth("small", "--part", "cylinder", "--size-mm", "20", "--max-edge-mm", "1",
              "--spacing-mm", "0.3", "--dent-radius-mm", "4", "--dent-depth-mm", "1", "--seed", "3")
box = synth("box", "--part", "box", "--size-mm", "20", "--spacing-mm", "0.4", "--seed", "4")
# Slow enough to be seen running on one thread: about 3 million points.
big = synth("big", "--part", "cylinder", "--size-mm", "60", "--max-edge-mm", "1",
            "--spacing-mm", "0.1", "--dents", "2", "--seed", "5")

log_path = os.path.join(root, "deltavold.log")
log = open(log_path, "w")
daemon = subprocess.Popen([deltavold, "--listen", "127.0.0.1:0", "--http-listen", "127.0.0.1:0",
                           "--data-dir", os.path.join(root, "data"), "--workers", "1",
                           "--job-threads", "1"], stderr=log)
ports = {}
for _ in range(2000):
    text = open(log_path).read()
    for key, pat in (("grpc", r"\(port ([0-9]+)\)"), ("http", r"\(http port ([0-9]+)\)")):
        m = re.search(pat, text)
        if m:
            ports[key] = int(m.group(1))
    if len(ports) == 2:
        break
    time.sleep(0.01)
if len(ports) != 2:
    print("deltavold did not start:\n" + open(log_path).read())
    daemon.kill()
    sys.exit(1)
server = ["--server", f"127.0.0.1:{ports['grpc']}"]
base = f"http://127.0.0.1:{ports['http']}"


def cli(*args, ok=(0,)):
    r = subprocess.run([deltavol, *args, *server, "--json"], capture_output=True, text=True)
    if r.returncode not in ok:
        raise SystemExit(f"deltavol {' '.join(args)}: exit {r.returncode}\n{r.stderr}")
    return json.loads(r.stdout) if r.stdout.strip() else {}


def inputs(case, mesh=None):
    return ["--mesh", os.path.join(mesh or case, "ref.stl"), "--scan", os.path.join(case, "scan.ply")]


try:
    done = cli("submit", *inputs(small), "--outputs", "stl,json,html", "--labels",
               "part_id=flange-7,station=cell-3", "--wait")
    failed = cli("submit", *inputs(small, box), "--labels", "part_id=flange-8", "--wait", ok=(3,))
    running = cli("submit", *inputs(big), "--priority", "5")
    queued = cli("submit", *inputs(small), "--skip-cache", "--labels", "order=4711")
    cancelled = cli("submit", *inputs(small), "--skip-cache")
    cli("cancel", cancelled["id"])
    for _ in range(600):
        if cli("get", running["id"])["state"] == "RUNNING":
            break
        time.sleep(0.05)
    ids = {"SUCCEEDED": done["id"], "FAILED": failed["id"], "RUNNING": running["id"],
           "QUEUED": queued["id"], "CANCELLED": cancelled["id"]}

    def dom(url):
        return subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                               "--dump-dom", url], capture_output=True, text=True,
                              timeout=120).stdout

    page = dom(base + "/")
    rows = {m.group(1): m.group(2) for m in
            re.finditer(r'<tr id="(j-[0-9a-f]{16})">(.*?)</tr>', page, re.S)}
    for state, jid in ids.items():
        row = rows.get(jid, "")
        check(row, f"a row for the {state} job {jid}")
        check(f'class="state {state}">{state}<' in row, f"{jid} shown {state}")
    check(cli("get", running["id"])["state"] == "RUNNING", "the big job still ran at the end")
    run_row = rows.get(ids["RUNNING"], "")
    check(re.search(r"[a-z_]+ <span class=\"bar\">.*?[0-9]+ %", run_row, re.S),
          "the running job's stage and progress")
    done_row = rows.get(ids["SUCCEEDED"], "")
    check("part_id=flange-7" in html.unescape(done_row) and "station=cell-3" in done_row,
          "the labels of the succeeded job")
    check(f'/jobs/{ids["SUCCEEDED"]}/outputs/report.html' in done_row, "its report.html link")
    check("mm&sup3;" in done_row or "mm³" in done_row, "its delta volume")
    check("does not match" in html.unescape(rows.get(ids["FAILED"], "")) or
          "scan" in rows.get(ids["FAILED"], ""), "the failed job's reason")
    check("order=4711" in rows.get(ids["QUEUED"], ""), "the queued job's label")
    check(not re.search(r"<script|src=\"http|href=\"http", page), "no scripts, nothing external")

    # A filter, the job page and the outputs through the page's links.
    only = dom(base + "/?state=FAILED")
    check(ids["FAILED"] in only and ids["SUCCEEDED"] not in only, "?state=FAILED filters")
    job_page = dom(base + f"/jobs/{ids['SUCCEEDED']}")
    outputs = [o["name"] for o in done["result"]["outputs"]]
    for name in outputs:
        check(f"/outputs/{name}\"" in job_page, f"the job page links {name}")
    fetched = os.path.join(root, "fetched")
    subprocess.run([deltavol, "fetch", ids["SUCCEEDED"], *server, "--out", fetched], check=True,
                   capture_output=True)
    for name in outputs:
        with urllib.request.urlopen(base + f"/jobs/{ids['SUCCEEDED']}/outputs/{name}") as r:
            body = r.read()
            if name == "report.html":
                check(r.headers["Content-Type"].startswith("text/html"), "report.html as HTML")
                check("default-src 'none'" in r.headers["Content-Security-Policy"], "its CSP")
        check(body == open(os.path.join(fetched, name), "rb").read(), f"{name} byte for byte")
    report = dom(base + f"/jobs/{ids['SUCCEEDED']}/outputs/report.html")
    check("Delta volume report" in report, "report.html renders from the page's link")

    def status(url, method="GET"):
        try:
            with urllib.request.urlopen(urllib.request.Request(url, method=method)) as r:
                return r.status
        except urllib.error.HTTPError as e:
            return e.code

    check(status(base + "/", "POST") == 405, "POST is refused (read-only)")
    check(status(base + f"/jobs/{ids['QUEUED']}", "DELETE") == 405, "DELETE is refused")
    check(status(base + "/jobs/j-0000000000000000") == 404, "an unknown job is 404")
    check(status(base + f"/jobs/{ids['SUCCEEDED']}/outputs/nothing.stl") == 404,
          "an unknown output is 404")
    check(status(base + "/?state=BOGUS") == 400, "a bad filter is 400")
    check(status(base + "/?label=" + "k" * 300 + "=v") == 400, "a filter too long is 400")
    check(status(base + "/../etc/passwd") in (400, 404), "no path outside the routes")

    if screenshot:
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                        "--hide-scrollbars", "--window-size=1400,520",
                        "--screenshot=" + os.path.abspath(screenshot), base + "/"],
                       capture_output=True, timeout=120)
    for jid in (ids["RUNNING"], ids["QUEUED"]):
        cli("watch", jid)
finally:
    daemon.send_signal(signal.SIGTERM)
    rc = daemon.wait(timeout=120)
    check(rc == 0, f"deltavold exit {rc}")

if failures:
    print("queue page: " + "; ".join(failures))
    print("log:\n" + open(log_path).read()[-3000:])
    sys.exit(1)
print("queue page: all checks passed")
