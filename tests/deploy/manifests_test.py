#!/usr/bin/python3
"""Parses every deployment manifest (deploy/k8s/*.yaml, deploy/compose*.yaml) and checks the
fields that matter for running deltavold replicas (issue 18): probes on the health services the
daemon serves, the store URL from the Secret, the shared blob volume, the drain fitting the grace
period, non-root, PDB and autoscaler pointing at the Deployment, and every DELTAVOL_* variable
being an option deltavold knows. usage: manifests_test.py ROOT DELTAVOLD_BIN"""
import glob
import os
import re
import subprocess
import sys

import yaml

root, deltavold = sys.argv[1], sys.argv[2]
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


help_text = subprocess.run([deltavold, "--help"], capture_output=True, text=True).stdout
options = set(re.findall(r"^\s+--([a-z][a-z-]*)", help_text, re.M))
check("store" in options and "lease" in options, "deltavold --help lists --store and --lease")


def env_is_option(name, where):
    if not name.startswith("DELTAVOL_"):
        return
    flag = name[len("DELTAVOL_"):].lower().replace("_", "-")
    check(flag in options, f"{where}: {name} is no deltavold option (--{flag})")


docs = {}
for path in sorted(glob.glob(os.path.join(root, "deploy/k8s/*.yaml"))):
    with open(path) as f:
        for d in yaml.safe_load_all(f):
            check(isinstance(d, dict) and "kind" in d, f"{path}: a document without kind")
            if isinstance(d, dict) and "kind" in d:
                docs[(d["kind"], d.get("metadata", {}).get("name"))] = d

kust = docs.get(("Kustomization", None))
check(kust is not None, "deploy/k8s/kustomization.yaml exists")
if kust:
    listed = set(kust["resources"])
    present = {os.path.basename(p) for p in glob.glob(os.path.join(root, "deploy/k8s/*.yaml"))}
    check(listed == present - {"kustomization.yaml"},
          f"kustomization lists every manifest: {sorted(listed)} vs {sorted(present)}")

dep = docs.get(("Deployment", "deltavold"))
check(dep is not None, "a Deployment named deltavold")
secret = docs.get(("Secret", "deltavol-store"))
check(secret is not None and "url" in secret.get("stringData", {}), "Secret deltavol-store has url")
pvc = docs.get(("PersistentVolumeClaim", "deltavol-blobs"))
check(pvc is not None and pvc["spec"]["accessModes"] == ["ReadWriteMany"],
      "the blobs PVC is ReadWriteMany (every replica mounts it)")
if dep:
    spec = dep["spec"]["template"]["spec"]
    labels = dep["spec"]["template"]["metadata"]["labels"]
    check(dep["spec"]["selector"]["matchLabels"].items() <= labels.items(),
          "the Deployment's selector matches its pods")
    (c,) = spec["containers"]
    env = {e["name"]: e for e in c["env"]}
    for name in env:
        env_is_option(name, "deployment.yaml")
    store = env.get("DELTAVOL_STORE", {}).get("valueFrom", {}).get("secretKeyRef", {})
    check(store == {"name": "deltavol-store", "key": "url"},
          "DELTAVOL_STORE comes from the Secret deltavol-store, key url")
    port = c["ports"][0]["containerPort"]
    check(env.get("DELTAVOL_LISTEN", {}).get("value", "").endswith(f":{port}"),
          "DELTAVOL_LISTEN is on the container port")
    # TLS and tokens on (issue 15): the probes use the plaintext health-only port.
    for name in ("DELTAVOL_TLS_CERT", "DELTAVOL_TLS_KEY", "DELTAVOL_TOKEN_FILE"):
        check(name in env, f"{name} is set (TLS and tokens on)")
    check("DELTAVOL_ALLOW_INSECURE" not in env, "no --allow-insecure")
    health = env.get("DELTAVOL_HEALTH_LISTEN", {}).get("value", "")
    hport = int(health.rsplit(":", 1)[1]) if ":" in health else -1
    check(hport in [p["containerPort"] for p in c["ports"]] and hport != port,
          "DELTAVOL_HEALTH_LISTEN is its own container port")
    secret_vols = {v["secret"]["secretName"] for v in spec.get("volumes", []) if "secret" in v}
    check({"deltavol-tls", "deltavol-tokens"} <= secret_vols,
          "the TLS and token Secrets are mounted")
    for name, sname in (("DELTAVOL_TLS_CERT", "deltavol-tls"),
                        ("DELTAVOL_TOKEN_FILE", "deltavol-tokens")):
        vol = [v["name"] for v in spec.get("volumes", []) if v.get("secret", {}).get("secretName") == sname]
        mnt = {m["name"]: m["mountPath"] for m in c.get("volumeMounts", [])}
        path_ = env.get(name, {}).get("value", "")
        check(vol and path_.startswith(mnt.get(vol[0], "?") + "/"), f"{name} is in the {sname} mount")
    check(docs.get(("Secret", "deltavol-tls"), {}).get("type") == "kubernetes.io/tls",
          "Secret deltavol-tls is of type kubernetes.io/tls")
    rp, lp = c.get("readinessProbe", {}), c.get("livenessProbe", {})
    port_grpc = port
    port = hport
    check(rp.get("grpc", {}).get("port") == port and not rp["grpc"].get("service"),
          "readiness: native gRPC probe on the overall status (NOT_SERVING while draining)")
    check(lp.get("grpc", {}).get("port") == port and
          lp["grpc"].get("service") == "deltavol.liveness",
          "liveness: gRPC probe on deltavol.liveness (serving while draining)")
    port = port_grpc
    res = c.get("resources", {})
    check(all(k in res.get(x, {}) for x in ("requests", "limits") for k in ("cpu", "memory")),
          "cpu and memory requests and limits")
    sc, psc = c.get("securityContext", {}), spec.get("securityContext", {})
    check(psc.get("runAsNonRoot") is True and psc.get("runAsUser", 0) != 0, "runs as non-root")
    check(sc.get("allowPrivilegeEscalation") is False and sc.get("readOnlyRootFilesystem") is True,
          "no privilege escalation, read-only root")
    pre = c.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
    check(pre[:1] == ["sleep"], "a preStop hook lets endpoints drop the pod first")
    drain = int(env.get("DELTAVOL_DRAIN_TIMEOUT", {}).get("value", "30"))
    sleep = int(pre[1]) if len(pre) > 1 else 0
    check(spec.get("terminationGracePeriodSeconds", 30) > drain + sleep,
          "the grace period exceeds preStop + the drain")
    mounts = {m["name"]: m["mountPath"] for m in c.get("volumeMounts", [])}
    vols = {v["name"]: v for v in spec.get("volumes", [])}
    data_dir = env.get("DELTAVOL_DATA_DIR", {}).get("value")
    blob_vol = [n for n, p in mounts.items() if p == data_dir]
    check(len(blob_vol) == 1 and
          vols[blob_vol[0]].get("persistentVolumeClaim", {}).get("claimName") == "deltavol-blobs",
          "the data dir is the shared blobs PVC")
    svc = docs.get(("Service", "deltavold"))
    check(svc is not None and svc["spec"]["selector"].items() <= labels.items(),
          "the Service selects the pods")
    if svc:
        check(svc["spec"]["ports"][0]["targetPort"] in (port, c["ports"][0]["name"]),
              "the Service targets the gRPC port")
    pdb = docs.get(("PodDisruptionBudget", "deltavold"))
    check(pdb is not None and pdb["spec"]["selector"]["matchLabels"].items() <= labels.items(),
          "the PDB selects the pods")
    so = docs.get(("ScaledObject", "deltavold"))
    check(so is not None and so["spec"]["scaleTargetRef"]["name"] == "deltavold",
          "the ScaledObject scales the Deployment")
    if so:
        (t,) = so["spec"]["triggers"]
        check(t["type"] == "postgresql" and "deltavol_jobs" in t["metadata"]["query"] and
              re.search(r"state IN \(1, 2\)", t["metadata"]["query"]),
              "the autoscaler counts queued and running jobs")
        ta = docs.get(("TriggerAuthentication", t["authenticationRef"]["name"]))
        check(ta is not None and ta["spec"]["secretTargetRef"][0] ==
              {"parameter": "connection", "name": "deltavol-store", "key": "url"},
              "the scaler connects with the store's Secret")

for path in sorted(glob.glob(os.path.join(root, "deploy/compose*.yaml"))):
    with open(path) as f:
        compose = yaml.safe_load(f)
    services = {n: s for n, s in compose["services"].items() if n.startswith("deltavold")}
    check(services, f"{path}: a deltavold service")
    for name, s in services.items():
        for k in s.get("environment", {}):
            env_is_option(k, f"{path} {name}")
        check("DELTAVOL_ALLOW_INSECURE" not in s.get("environment", {}),
              f"{path} {name}: no --allow-insecure")
        mounts = [v.split(":")[1] for v in s.get("volumes", []) if isinstance(v, str)]
        check("/etc/deltavol/tls" in mounts and "/etc/deltavol/tokens" in mounts,
              f"{path} {name}: the TLS files and the token file are mounted")
    if "postgres" in compose["services"]:
        check(len(services) >= 2, f"{path}: at least 2 replicas")
        stores = {s["environment"]["DELTAVOL_STORE"] for s in services.values()}
        check(len(stores) == 1 and next(iter(stores)).startswith("postgresql://"),
              f"{path}: the replicas share one PostgreSQL store")
        vols = {tuple(s["volumes"]) for s in services.values()}
        check(len(vols) == 1, f"{path}: the replicas mount the same blob volume")
        host_ports = [p.split(":")[0] for s in services.values() for p in s["ports"]]
        check(len(set(host_ports)) == len(host_ports), f"{path}: distinct host ports")
        check("healthcheck" in compose["services"]["postgres"] and all(
            s["depends_on"]["postgres"]["condition"] == "service_healthy" for s in services.values()),
            f"{path}: the replicas wait for a healthy PostgreSQL")

# The image's own defaults: real options, TLS and tokens on, the health check on the health port.
with open(os.path.join(root, "Dockerfile")) as f:
    dockerfile = f.read().split("FROM debian:12-slim")[-1]  # the runtime stage
image_env = dict(re.findall(r"(DELTAVOL_[A-Z_]+)=(\S+)", dockerfile))
for k in image_env:
    env_is_option(k, "Dockerfile")
for k in ("DELTAVOL_TLS_CERT", "DELTAVOL_TLS_KEY", "DELTAVOL_TOKEN_FILE"):
    check(k in image_env, f"Dockerfile sets {k}")
hc = re.search(r'HEALTHCHECK.*?CMD \[(.*?)\]', dockerfile, re.S)
check(hc is not None and image_env.get("DELTAVOL_HEALTH_LISTEN", "?") in hc.group(1),
      "the image's HEALTHCHECK asks its plaintext health port")

if failures:
    print("deploy manifests:\n  " + "\n  ".join(failures))
    sys.exit(1)
print(f"deploy manifests: {len(docs)} Kubernetes objects and the compose files checked")
