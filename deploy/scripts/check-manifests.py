#!/usr/bin/env python3
"""check-manifests.py DEPLOY_DIR [BLUSHD] -- static checks of deploy/.

There is no Kubernetes cluster and no Docker engine where the project is
built and tested, so this checks what can be checked without one:

  k8s/*.yaml       YAML parses; every object has apiVersion, kind and
                   metadata.name; the fields each kind requires are there;
                   cross references resolve (selectors match the pod
                   labels, probes and Services name container ports that
                   exist, volumes, ConfigMap, Secret and PVC exist, the HPA
                   and PDB point at the Deployment); kustomization lists
                   every manifest.
  docker-compose   parses; three blushd services and haproxy built from
                   deploy/Dockerfile; env_file and named volumes exist.
  Dockerfile       Debian 12 base, stages build/runtime/haproxy, the build
                   runs scripts/install-deps.sh, the final stage runs
                   as a non-root numeric user, every COPY source exists.
  blushd.conf      keys are the ones blushd-run.sh and the unit read; with
                   BLUSHD, every option in BLUSHD_LIMITS (conf and
                   ConfigMap) is one `blushd --help` lists.

Prints one line per problem and exits 1 if there is any.
"""
import os
import re
import subprocess
import sys

import yaml

problems = []


def bad(where, msg):
    problems.append(f"{where}: {msg}")


def get(d, path, where):
    """d['a']['b']... or a problem and None."""
    cur = d
    for key in path.split("."):
        if not isinstance(cur, dict) or key not in cur:
            bad(where, f"missing {path}")
            return None
        cur = cur[key]
    return cur


def load_all(path):
    try:
        with open(path) as f:
            return [d for d in yaml.safe_load_all(f) if d is not None]
    except (OSError, yaml.YAMLError) as e:
        bad(path, f"does not parse: {e}")
        return []


KEYS = {"BLUSHD_SUBJECTS", "BLUSHD_LISTEN", "BLUSHD_METRICS", "BLUSHD_TOKENS", "BLUSHD_NAME",
        "BLUSHD_LIMITS", "BLUSHD_BIN", "BLUSHD_BUS", "BLUSHD_BUS_NAME"}


def check_limits(where, text, options):
    if options is None:
        return
    words = text.split()
    i = 0
    while i < len(words):
        w = words[i]
        if not w.startswith("--"):
            bad(where, f"BLUSHD_LIMITS: \"{w}\" is not an option")
            i += 1
            continue
        if w[2:] not in options:
            bad(where, f"BLUSHD_LIMITS: blushd has no option {w}")
        if i + 1 >= len(words) or not re.fullmatch(r"[0-9]+", words[i + 1]):
            bad(where, f"BLUSHD_LIMITS: {w} needs a whole number")
        i += 2


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    root = sys.argv[1]
    src = os.path.dirname(os.path.abspath(root.rstrip("/")))
    options = None
    if len(sys.argv) > 2:
        out = subprocess.run([sys.argv[2], "--help"], capture_output=True, text=True, timeout=10).stdout
        options = set(re.findall(r"^\s+--([a-z][a-z-]*)", out, re.M))
        if not options:
            bad(sys.argv[2], "--help lists no options")

    # ---- Kubernetes ----
    kdir = os.path.join(root, "k8s")
    objs = {}
    files = sorted(f for f in os.listdir(kdir) if f.endswith(".yaml"))
    for f in files:
        if f == "kustomization.yaml":
            continue
        for d in load_all(os.path.join(kdir, f)):
            where = f"k8s/{f}"
            for k in ("apiVersion", "kind"):
                if k not in d:
                    bad(where, f"object without {k}")
            name = (d.get("metadata") or {}).get("name")
            if not name:
                bad(where, f"{d.get('kind')} without metadata.name")
            objs[(d.get("kind"), name)] = (where, d)
    kust = load_all(os.path.join(kdir, "kustomization.yaml"))
    if kust:
        listed = set(kust[0].get("resources") or [])
        for f in files:
            if f != "kustomization.yaml" and f not in listed:
                bad("k8s/kustomization.yaml", f"does not list {f}")
        for r in listed:
            if not os.path.exists(os.path.join(kdir, r)):
                bad("k8s/kustomization.yaml", f"lists {r}, which does not exist")

    def need(kind, name, where):
        if (kind, name) not in objs:
            bad(where, f"refers to {kind} {name}, which no manifest defines")

    want = {"Deployment": "apps/v1", "Service": "v1", "ConfigMap": "v1", "Secret": "v1",
            "PersistentVolumeClaim": "v1", "HorizontalPodAutoscaler": "autoscaling/v2",
            "PodDisruptionBudget": "policy/v1"}
    for kind, api in want.items():
        found = [d for (k, _), (_, d) in objs.items() if k == kind]
        if not found:
            bad("k8s", f"no {kind}")
        for d in found:
            if d.get("apiVersion") != api:
                bad("k8s", f"{kind} {d['metadata']['name']}: apiVersion {d.get('apiVersion')}, expected {api}")

    deps = [(w, d) for (k, _), (w, d) in objs.items() if k == "Deployment"]
    pod_labels, port_names, deploy_name = {}, set(), None
    for where, d in deps:
        deploy_name = d["metadata"]["name"]
        sel = get(d, "spec.selector.matchLabels", where) or {}
        pod_labels = get(d, "spec.template.metadata.labels", where) or {}
        for k, v in sel.items():
            if pod_labels.get(k) != v:
                bad(where, f"selector {k}={v} does not match the pod labels")
        spec = get(d, "spec.template.spec", where) or {}
        vols = {v["name"]: v for v in spec.get("volumes", [])}
        for v in vols.values():
            if "persistentVolumeClaim" in v:
                need("PersistentVolumeClaim", v["persistentVolumeClaim"]["claimName"], where)
            if "secret" in v:
                need("Secret", v["secret"]["secretName"], where)
            if "configMap" in v:
                need("ConfigMap", v["configMap"]["name"], where)
        sc = spec.get("securityContext", {})
        if not sc.get("runAsNonRoot"):
            bad(where, "pod securityContext without runAsNonRoot")
        if not spec.get("terminationGracePeriodSeconds"):
            bad(where, "no terminationGracePeriodSeconds")
        for c in spec.get("containers", []):
            cw = f"{where} container {c.get('name')}"
            if not c.get("image"):
                bad(cw, "no image")
            names = {p.get("name"): p.get("containerPort") for p in c.get("ports", [])}
            port_names |= set(names)
            for probe in ("readinessProbe", "livenessProbe"):
                p = c.get(probe)
                if not p:
                    bad(cw, f"no {probe}")
                    continue
                hg = p.get("httpGet") or {}
                # Readiness may be /readyz (--bus: the stage is joined).
                if hg.get("path") != "/healthz" and not (probe == "readinessProbe" and hg.get("path") == "/readyz"):
                    bad(cw, f"{probe} is not GET /healthz")
                port = hg.get("port")
                if isinstance(port, str) and port not in names:
                    bad(cw, f"{probe} names port {port}, which the container does not declare")
            if not (c.get("lifecycle") or {}).get("preStop"):
                bad(cw, "no preStop hook (clients would reconnect to a pod still in the endpoints)")
            res = c.get("resources") or {}
            for k in ("cpu", "memory"):
                if k not in (res.get("requests") or {}):
                    bad(cw, f"no resources.requests.{k}")
            for m in c.get("volumeMounts", []):
                if m["name"] not in vols:
                    bad(cw, f"mounts volume {m['name']}, which the pod does not define")
            for ef in c.get("envFrom", []):
                if "configMapRef" in ef:
                    need("ConfigMap", ef["configMapRef"]["name"], cw)
                if "secretRef" in ef:
                    need("Secret", ef["secretRef"]["name"], cw)
            if not (c.get("securityContext") or {}).get("readOnlyRootFilesystem"):
                bad(cw, "root filesystem not read-only")

    # The NATS StatefulSet (--bus): its Services select its pods.
    sts_labels = [(get(d, "spec.template.metadata.labels", w) or {}) for (k, _), (w, d) in objs.items()
                  if k == "StatefulSet"]
    for (k, n), (w, d) in objs.items():
        if k == "StatefulSet":
            if d.get("apiVersion") != "apps/v1":
                bad(w, f"StatefulSet {n}: apiVersion {d.get('apiVersion')}, expected apps/v1")
            if (d.get("spec") or {}).get("serviceName") not in {nm for (kk, nm) in objs if kk == "Service"}:
                bad(w, f"StatefulSet {n}: serviceName names no Service")
            for c in (get(d, "spec.template.spec", w) or {}).get("containers", []):
                port_names |= {p.get("name") for p in c.get("ports", [])}
    env_maps = {ef["configMapRef"]["name"] for (k, _), (w, d) in objs.items() if k == "Deployment"
                for c in (get(d, "spec.template.spec", w) or {}).get("containers", [])
                for ef in c.get("envFrom", []) if "configMapRef" in ef}
    for (kind, name), (where, d) in objs.items():
        if kind == "Service":
            sel = (d.get("spec") or {}).get("selector") or {}
            pods = [pod_labels] + sts_labels
            if not sel or not any(all(pl.get(k) == v for k, v in sel.items()) for pl in pods):
                bad(where, f"Service {name} selects no pod of the Deployment")
            for p in d["spec"].get("ports", []):
                tp = p.get("targetPort")
                if isinstance(tp, str) and tp not in port_names:
                    bad(where, f"Service {name} targets port {tp}, which no container declares")
        elif kind == "HorizontalPodAutoscaler":
            ref = get(d, "spec.scaleTargetRef", where) or {}
            if ref.get("kind") != "Deployment" or ref.get("name") != deploy_name:
                bad(where, "scaleTargetRef is not the Deployment")
            mn, mx = d["spec"].get("minReplicas", 1), d["spec"].get("maxReplicas")
            if not mx or mn > mx:
                bad(where, f"minReplicas {mn} / maxReplicas {mx}")
            if not d["spec"].get("metrics"):
                bad(where, "no metrics")
        elif kind == "PodDisruptionBudget":
            sel = get(d, "spec.selector.matchLabels", where) or {}
            if any(pod_labels.get(k) != v for k, v in sel.items()):
                bad(where, "selector does not match the pods")
            if "minAvailable" not in d["spec"] and "maxUnavailable" not in d["spec"]:
                bad(where, "neither minAvailable nor maxUnavailable")
        elif kind == "ConfigMap" and name in env_maps:
            data = d.get("data") or {}
            for k in data:
                if k not in KEYS:
                    bad(where, f"key {k} is not read by blushd-run.sh")
            if "BLUSHD_LIMITS" in data:
                check_limits(where, data["BLUSHD_LIMITS"], options)
        elif kind == "Secret":
            if "tokens" not in (d.get("stringData") or {}) and "tokens" not in (d.get("data") or {}):
                bad(where, "Secret has no key tokens")
        elif kind == "PersistentVolumeClaim":
            if "ReadWriteMany" not in (d.get("spec") or {}).get("accessModes", []):
                bad(where, "the shared subjects volume must be ReadWriteMany")

    # ---- blushd.conf.example ----
    conf = os.path.join(root, "blushd.conf.example")
    try:
        with open(conf) as f:
            for n, line in enumerate(f, 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                k, sep, v = line.partition("=")
                if not sep or k not in KEYS:
                    bad(f"blushd.conf.example:{n}", f"not a KEY=VALUE line of a known key: {line}")
                elif '"' in v or "'" in v or "$" in v:
                    bad(f"blushd.conf.example:{n}", "quotes or $ mean different things to systemd and compose")
                elif k == "BLUSHD_LIMITS":
                    check_limits(f"blushd.conf.example:{n}", v, options)
    except OSError as e:
        bad(conf, str(e))

    # ---- docker-compose.yml ----
    comp = load_all(os.path.join(root, "docker-compose.yml"))
    if comp:
        c = comp[0]
        svcs = c.get("services") or {}
        for s in ("blushd1", "blushd2", "blushd3", "haproxy"):
            if s not in svcs:
                bad("docker-compose.yml", f"no service {s}")
        for s, d in svcs.items():
            b = d.get("build")
            if b:
                df = os.path.normpath(os.path.join(root, b.get("context", "."), b.get("dockerfile", "Dockerfile")))
                if not os.path.exists(df):
                    bad("docker-compose.yml", f"{s}: Dockerfile {df} does not exist")
            ef = d.get("env_file")
            if ef and not os.path.exists(os.path.join(root, ef)):
                bad("docker-compose.yml", f"{s}: env_file {ef} does not exist")
            for v in d.get("volumes", []):
                vn = v.split(":")[0]
                if not vn.startswith((".", "/")) and vn not in (c.get("volumes") or {}):
                    bad("docker-compose.yml", f"{s}: volume {vn} is not declared")
            for sec in d.get("secrets", []):
                sn = sec if isinstance(sec, str) else sec.get("source")
                if sn not in (c.get("secrets") or {}):
                    bad("docker-compose.yml", f"{s}: secret {sn} is not declared")
        env = (svcs.get("haproxy") or {}).get("environment") or {}
        for i in (1, 2, 3):
            if f"BLUSHD{i}_ADDR" not in env:
                bad("docker-compose.yml", f"haproxy: no BLUSHD{i}_ADDR")

    # ---- Dockerfile ----
    try:
        with open(os.path.join(root, "Dockerfile")) as f:
            lines = [l.rstrip("\n") for l in f]
        text = "\n".join(lines)
        stages = re.findall(r"^FROM\s+(\S+)(?:\s+AS\s+(\S+))?", text, re.M | re.I)
        names = [s[1] for s in stages]
        for s in ("build", "runtime", "haproxy"):
            if s not in names:
                bad("Dockerfile", f"no stage {s}")
        base = re.search(r"^ARG DEBIAN_IMAGE=(\S+)", text, re.M)
        if not base or not re.fullmatch(r"debian:(12|bookworm)(-slim)?", base.group(1)):
            bad("Dockerfile", "base image is not Debian 12")
        if "scripts/install-deps.sh" not in text:
            bad("Dockerfile", "the build stage does not run scripts/install-deps.sh")
        runtime = text.split("AS runtime", 1)[-1].split("AS haproxy", 1)[0]
        user = re.findall(r"^USER\s+(\S+)", runtime, re.M)
        if not user or user[-1].split(":")[0] in ("root", "0"):
            bad("Dockerfile", "the runtime stage does not end as a non-root user")
        run_lines = "\n".join(l for l in runtime.splitlines() if not l.lstrip().startswith("#"))
        if re.search(r"[a-z0-9]-dev\b|build-essential|cmake|install-deps", run_lines):
            bad("Dockerfile", "the runtime stage installs build tools")
        for m in re.finditer(r"^COPY\s+(?!--from)(.+)$", text, re.M):
            parts = m.group(1).split()
            for p in parts[:-1]:
                if p != "." and not os.path.exists(os.path.join(src, p)):
                    bad("Dockerfile", f"COPY source {p} does not exist")
    except OSError as e:
        bad("Dockerfile", str(e))

    for p in problems:
        print(p)
    if not problems:
        print(f"deploy/ manifests: {len(objs)} Kubernetes objects, compose, Dockerfile, blushd.conf: all checks pass")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
