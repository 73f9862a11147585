#!/usr/bin/env python3
"""deltavol Python client: the proof that an MES written in another language can integrate.

Talks to deltavold through the gRPC API in proto/deltavol/v1 only, with stubs generated from
those .proto files by protoc and grpc_python_plugin (the build does it: see
client/python/CMakeLists.txt; DELTAVOL_PY_STUBS points at the generated directory).

As a library:
    client = DeltavolClient("127.0.0.1:50051")     # or, on a network (docs/security.md):
    # DeltavolClient("deltavol.plant:50051", ca_file="ca.crt", token=os.environ["DELTAVOL_TOKEN"])
    mesh = client.upload(open("ref.stl", "rb").read())       # only if the server lacks it
    scan = client.upload(open("scan.ply", "rb").read())
    job = client.submit(mesh, scan, "ref.stl", "scan.ply", labels={"part_id": "P-1"})
    job = client.watch(job.id, on_update=print)               # until SUCCEEDED/FAILED/CANCELLED
    client.fetch(job, "out/P-1")                              # delta.stl, region-*.stl, report.json

As a command (one JSON document on stdout, progress on stderr):
    deltavol_client.py --server HOST:PORT --mesh ref.stl --scan scan.ply --out DIR [--part-id ID]
                       [--ca-file CA.pem [--token T]]       (token default: $DELTAVOL_TOKEN)
Exit codes: 0 job succeeded, 1 job failed or cancelled, 2 bad arguments, 5 server unavailable,
6 refused (no valid token, or its role may not).
"""
import argparse
import hashlib
import json
import os
import sys
import time

sys.path.insert(0, os.environ.get("DELTAVOL_PY_STUBS", os.path.join(os.path.dirname(__file__), "gen")))

import grpc  # noqa: E402  (Debian: python3-grpcio)
from google.protobuf import json_format  # noqa: E402
from deltavol.v1 import cas_pb2, cas_pb2_grpc, jobs_pb2, jobs_pb2_grpc  # noqa: E402

CHUNK = 1 << 20
FINISHED = (jobs_pb2.SUCCEEDED, jobs_pb2.FAILED, jobs_pb2.CANCELLED)


class DeltavolClient:
    def __init__(self, target, timeout=30.0, retries=6, ca_file=None, token=None):
        """TLS when ca_file (PEM) is given; token: the bearer token, sent over TLS only."""
        self.timeout = timeout
        self.retries = retries
        options = [("grpc.max_receive_message_length", 16 << 20)]
        if ca_file:
            with open(ca_file, "rb") as f:
                creds = grpc.ssl_channel_credentials(root_certificates=f.read())
            if token:
                creds = grpc.composite_channel_credentials(
                    creds, grpc.access_token_call_credentials(token))
            self.channel = grpc.secure_channel(target, creds, options=options)
        elif token:
            raise ValueError("a token is sent only over TLS: give ca_file")
        else:
            self.channel = grpc.insecure_channel(target, options=options)
        self.cas = cas_pb2_grpc.ContentStoreStub(self.channel)
        self.jobs = jobs_pb2_grpc.JobsStub(self.channel)

    def _retry(self, call):
        """Retries UNAVAILABLE (and a full queue) with exponential backoff."""
        delay = 0.2
        for attempt in range(self.retries + 1):
            try:
                return call()
            except grpc.RpcError as e:
                retry = e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.RESOURCE_EXHAUSTED,
                                     grpc.StatusCode.ABORTED)
                if not retry or attempt == self.retries:
                    raise
                time.sleep(delay)
                delay = min(delay * 2, 10.0)

    @staticmethod
    def digest_of(data):
        return cas_pb2.Digest(hash=hashlib.sha256(data).hexdigest(), size_bytes=len(data))

    def upload(self, data):
        """Uploads `data` unless the server has it; resumes an interrupted upload."""
        d = self.digest_of(data)
        missing = self._retry(lambda: self.cas.FindMissing(
            cas_pb2.FindMissingRequest(digests=[d]), timeout=self.timeout)).missing
        if not missing:
            return d

        def attempt():
            status = self.cas.QueryWriteStatus(cas_pb2.QueryWriteStatusRequest(digest=d),
                                               timeout=self.timeout)
            if status.complete:
                return
            start = status.committed_size

            def chunks():
                offset = start
                while True:
                    piece = data[offset:offset + CHUNK]
                    end = offset + len(piece)
                    yield cas_pb2.WriteRequest(digest=d if offset == start else None,
                                               write_offset=offset, data=piece,
                                               finish_write=end == len(data))
                    offset = end
                    if offset >= len(data):
                        return

            self.cas.Write(chunks(), timeout=self.timeout + len(data) / 10e6)

        self._retry(attempt)
        return d

    def read(self, digest):
        out = bytearray()
        for chunk in self.cas.Read(cas_pb2.ReadRequest(digest=digest),
                                   timeout=self.timeout + digest.size_bytes / 10e6):
            out += chunk.data
        if hashlib.sha256(out).hexdigest() != digest.hash or len(out) != digest.size_bytes:
            raise IOError(f"blob {digest.hash} arrived corrupted")
        return bytes(out)

    def submit(self, mesh, scan, mesh_name, scan_name, settings=None, labels=None, priority=0,
               request_id=""):
        req = jobs_pb2.SubmitRequest(mesh=mesh, scan=scan, mesh_name=mesh_name,
                                     scan_name=scan_name, priority=priority,
                                     labels=labels or {}, request_id=request_id)
        if settings:
            json_format.ParseDict(settings, req.settings)
        return self._retry(lambda: self.jobs.Submit(req, timeout=self.timeout))

    def get(self, job_id):
        return self._retry(lambda: self.jobs.Get(jobs_pb2.GetJobRequest(id=job_id),
                                                 timeout=self.timeout))

    def watch(self, job_id, on_update=None):
        """Follows the job to the end; re-attaches if the stream breaks (server restart)."""
        last = None
        for attempt in range(self.retries + 1):
            try:
                for job in self.jobs.Watch(jobs_pb2.WatchJobRequest(id=job_id)):
                    last = job
                    if on_update:
                        on_update(job)
                    if job.state in FINISHED:
                        return job
            except grpc.RpcError as e:
                if e.code() != grpc.StatusCode.UNAVAILABLE or attempt == self.retries:
                    raise
                time.sleep(min(0.2 * 2 ** attempt, 10.0))
        return last if last is not None else self.get(job_id)

    def fetch(self, job, out_dir):
        os.makedirs(out_dir, exist_ok=True)
        paths = []
        for output in job.result.outputs:
            if "/" in output.name or output.name.startswith("."):
                raise ValueError(f"unsafe output name {output.name!r}")
            path = os.path.join(out_dir, output.name)
            tmp = path + ".part"
            with open(tmp, "wb") as f:
                f.write(self.read(output.digest))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            paths.append(path)
        return paths


def main(argv):
    ap = argparse.ArgumentParser(description="Upload, submit, watch and fetch a deltavol job.")
    ap.add_argument("--server", default=os.environ.get("DELTAVOL_SERVER", "127.0.0.1:50051"))
    ap.add_argument("--mesh", required=True)
    ap.add_argument("--scan", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--part-id", default="")
    ap.add_argument("--priority", type=int, default=0)
    ap.add_argument("--ca-file", default=None, help="TLS: the CA bundle (PEM) of the server")
    ap.add_argument("--token", default=os.environ.get("DELTAVOL_TOKEN"), help="bearer token")
    args = ap.parse_args(argv)
    try:
        client = DeltavolClient(args.server, ca_file=args.ca_file, token=args.token)
    except (OSError, ValueError) as e:
        print(f"deltavol_client: {e}", file=sys.stderr)
        return 2
    try:
        with open(args.mesh, "rb") as f:
            mesh = client.upload(f.read())
        with open(args.scan, "rb") as f:
            scan = client.upload(f.read())
        labels = {"part_id": args.part_id} if args.part_id else {}
        job = client.submit(mesh, scan, os.path.basename(args.mesh), os.path.basename(args.scan),
                            labels=labels, priority=args.priority)
        print(f"{job.id} {jobs_pb2.JobState.Name(job.state)}", file=sys.stderr)
        job = client.watch(job.id, on_update=lambda j: print(
            f"{j.id} {jobs_pb2.JobState.Name(j.state)} {100 * j.progress:.0f}% {j.stage}",
            file=sys.stderr))
        files = client.fetch(job, args.out) if job.state == jobs_pb2.SUCCEEDED else []
    except OSError as e:
        print(f"deltavol_client: {e}", file=sys.stderr)
        return 2
    except grpc.RpcError as e:
        print(f"deltavol_client: {e.code().name}: {e.details()}", file=sys.stderr)
        if e.code() in (grpc.StatusCode.UNAUTHENTICATED, grpc.StatusCode.PERMISSION_DENIED):
            return 6
        return 5 if e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED) else 2
    print(json.dumps({
        "job": job.id,
        "state": jobs_pb2.JobState.Name(job.state),
        "total_volume_mm3": job.result.total_volume_mm3,
        "regions": job.result.regions,
        "files": files,
        "error": job.error.message,
    }, indent=2))
    return 0 if job.state == jobs_pb2.SUCCEEDED else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
