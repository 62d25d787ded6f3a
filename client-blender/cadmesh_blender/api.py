"""The daemon's gRPC API as the add-on uses it: one connection, the token and a client id on
every call, and the calls the add-on needs. Holds no geometry logic of its own."""

import hashlib
import os

import grpc
from cadmesh.v1 import cadmesh_pb2 as pb
from cadmesh.v1 import cadmesh_pb2_grpc as rpc

from . import payload

CHUNK = 1 << 20


class DaemonError(Exception):
    """A failed call, in plain words (the daemon's message names the file or part)."""


def _explain(e: grpc.RpcError, url: str) -> DaemonError:
    code = e.code()
    if code == grpc.StatusCode.UNAVAILABLE:
        return DaemonError(f"cannot reach cadmeshd at {url}: is it running? ({e.details()})")
    if code == grpc.StatusCode.UNAUTHENTICATED:
        return DaemonError(
            f"cadmeshd at {url} refused the token: set it in the add-on's preferences"
        )
    if code == grpc.StatusCode.CANCELLED:
        return DaemonError("cancelled")
    return DaemonError(e.details() or str(code))


class Daemon:
    def __init__(self, url: str, token: str = "", ca_file: str = ""):
        self.url = url
        target = url.split("://", 1)[-1].rstrip("/")
        if url.startswith("https://"):
            root = open(ca_file, "rb").read() if ca_file else None
            self.channel = grpc.secure_channel(target, grpc.ssl_channel_credentials(root))
        else:
            self.channel = grpc.insecure_channel(target)
        self.stub = rpc.CadmeshStub(self.channel)
        self.metadata = [("x-cadmesh-client", f"blender-{os.getpid()}")]
        if token:
            self.metadata.append(("authorization", f"Bearer {token}"))

    def _call(self, method, request, timeout=None):
        try:
            return method(request, metadata=self.metadata, timeout=timeout)
        except grpc.RpcError as e:
            raise _explain(e, self.url) from None

    def _stream(self, method, request):
        try:
            yield from method(request, metadata=self.metadata)
        except grpc.RpcError as e:
            raise _explain(e, self.url) from None

    def close(self):
        self.channel.close()

    def health(self) -> str:
        """The daemon's version, if it answers."""
        return self._call(self.stub.GetServerStatus, pb.ServerStatusRequest(), timeout=5).version

    def import_file(self, path: str, on_progress=lambda phase, fraction: None) -> pb.ImportResult:
        """Imports `path`: by path when the daemon may read it, else uploaded."""
        try:
            events = self.stub.ImportPath(pb.ImportPathRequest(path=path), metadata=self.metadata)
            return self._import_events(events, on_progress)
        except grpc.RpcError as e:
            if e.code() not in (grpc.StatusCode.PERMISSION_DENIED, grpc.StatusCode.NOT_FOUND):
                raise _explain(e, self.url) from None
        return self._upload(path, on_progress)

    def _import_events(self, events, on_progress) -> pb.ImportResult:
        for e in events:
            kind = e.WhichOneof("body")
            if kind == "progress":
                on_progress(e.progress.phase, e.progress.fraction)
            elif kind == "result":
                return e.result
        raise DaemonError("the daemon ended the import without a result")

    def _upload(self, path: str, on_progress) -> pb.ImportResult:
        size = os.path.getsize(path)
        name = os.path.basename(path)
        state = self._call(self.stub.BeginUpload, pb.BeginUploadRequest(file_name=name, size=size))
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            while True:
                block = f.read(CHUNK)
                if not block:
                    break
                digest.update(block)
                state = self._call(
                    self.stub.PutChunk,
                    pb.PutChunkRequest(
                        upload_id=state.upload_id, offset=state.received, data=block
                    ),
                )
                on_progress("upload", state.received / max(size, 1))
        request = pb.FinishUploadRequest(upload_id=state.upload_id, sha256=digest.hexdigest())
        try:
            return self._import_events(
                self.stub.FinishUpload(request, metadata=self.metadata), on_progress
            )
        except grpc.RpcError as e:
            raise _explain(e, self.url) from None

    def scene(self, scene_id: str) -> pb.Scene:
        return self._call(self.stub.GetScene, pb.SceneRef(scene_id=scene_id))

    def tessellate(
        self, scene_id, selector, params=None, uv=None, on_progress=None, part_triangles=0
    ):
        request = pb.TessellateRequest(
            scene_id=scene_id, selector=selector, part_triangles=part_triangles
        )
        if params is not None:
            request.params.CopyFrom(params)
        if uv is not None:
            request.uv.CopyFrom(uv)
        for e in self._stream(self.stub.Tessellate, request):
            kind = e.WhichOneof("body")
            if kind == "progress" and on_progress:
                on_progress(e.progress.phase, e.progress.fraction)
            elif kind == "result":
                return e.result
        raise DaemonError("the daemon ended the tessellation without a result")

    def mesh(self, scene_id: str, part_id: str) -> payload.MeshData:
        header, data = None, bytearray()
        for chunk in self._stream(
            self.stub.FetchMesh, pb.PartRef(scene_id=scene_id, part_id=part_id)
        ):
            kind = chunk.WhichOneof("body")
            if kind == "header":
                header = chunk.header
            elif kind == "data":
                data += chunk.data
        if header is None:
            raise DaemonError(f"the daemon sent no mesh for part {part_id}")
        return payload.decode(header, bytes(data))

    def export(self, scene_id: str, path: str, request: pb.ExportRequest, on_progress=None):
        """Writes the scene as the daemon exports it (what `cadmesh convert` writes) to `path`,
        complete or not at all; the file's header (levels, structure, hidden-geometry report)."""
        request.scene_id = scene_id
        partial = f"{path}.partial-{os.getpid()}"
        header, written = None, 0
        try:
            with open(partial, "wb") as f:
                for chunk in self._stream(self.stub.Export, request):
                    kind = chunk.WhichOneof("body")
                    if kind == "progress" and on_progress:
                        on_progress("export", chunk.progress.done / max(chunk.progress.total, 1))
                    elif kind == "header":
                        header = chunk.header
                    elif kind == "data":
                        f.write(chunk.data)
                        written += len(chunk.data)
            if header is None or written != header.size:
                raise DaemonError("the export stream ended early")
            os.replace(partial, path)
        finally:
            if os.path.exists(partial):
                os.remove(partial)
        return header

    def profiles(self, scene_id: str) -> list:
        """The scene's export profiles' names."""
        listed = self._call(self.stub.ListExportProfiles, pb.SceneRef(scene_id=scene_id))
        return [p.name for p in listed.profiles]

    def stats(self, scene_id: str):
        return self._call(self.stub.GetStats, pb.StatsRequest(scene_id=scene_id))

    def edit_charts(self, scene_id, part_id, merge=None, split=None, reset=False, options=None):
        """Merges / splits / resets a part's charts (and repacks with `options`); the new
        charts. A merge that cannot flatten is refused with the daemon's reason."""
        request = pb.EditChartsRequest(scene_id=scene_id, part_id=part_id)
        if merge is not None:
            request.merge.ids.extend(merge)
        elif split is not None:
            request.split.ids.extend(split)
        elif reset:
            request.reset = True
        if options is not None:
            request.options.CopyFrom(options)
        return self._call(self.stub.EditCharts, request)
