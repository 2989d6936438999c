"""The simulated motion and its reference as one animated glTF 2.0 binary (``motion.glb``).

Two characters, ``simulated`` and ``reference``, each a node tree that mirrors the character's
bodies (node ``sim_<part>`` / ``ref_<part>``: a body frame; its mesh is that body's capsules,
spheres and boxes, made by trimesh, in the body frame). Each body node's rotation is animated
(its rotation relative to its parent body), the root body's translation too; the keys are the
physics steps (``hz``), interpolation LINEAR. The reference character hangs under a node moved
by ``reference_offset`` [m, diffwalk's world], so that the two stand side by side.

Axes: glTF is Y up. The scene is written in Blender's glTF convention for a Z-up world:
glTF ``(x, y, z) = (x_w, z_w, -y_w)`` (a -90 degree turn about X), applied to the root
bodies' keys and the reference offset only (below them everything is in body frames), so
that Blender's importer, which turns glTF's Y up back into Z up, shows diffwalk's world
unchanged: Z up, the walk along +X.

A terrain mesh, when there is one, is given as ``terrain=(vertices (n, 3), faces (m, 3))`` in
diffwalk's world and becomes a static node ``terrain``.

:func:`read_glb_poses` reads a file back with pygltflib (accessors, node tree, keys) and gives
the body frames per key in diffwalk's world, which is what the tests compare with the
simulator's forward kinematics.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ..character import Articulation
from ..character.articulation import GEOM_BOX, GEOM_CAPSULE, GEOM_SPHERE, quat_to_matrix
from ..motion.rotations import quat_mul

GLTF_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""``v_gltf = GLTF_FROM_WORLD @ v_world``: Z up to glTF's Y up (Blender's convention)"""
_Q_GLTF_FROM_WORLD = np.array([-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # the same, (x, y, z, w)

COLORS = {"simulated": (1.0, 0.50, 0.05, 1.0), "reference": (0.6, 0.6, 0.6, 1.0), "terrain": (0.8, 0.8, 0.75, 1.0)}
PREFIX = {"simulated": "sim_", "reference": "ref_"}

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def body_meshes(art: Articulation, sections: int = 12) -> list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """per body its shapes as one triangle mesh in the body frame: (vertices, normals, faces),
    or None for a body without shapes"""
    import trimesh

    parts: list[list] = [[] for _ in range(art.body_count)]
    for g in range(art.geom_count):
        size = np.asarray(art.geom_size[g], dtype=float)
        t = int(art.geom_type[g])
        if t == GEOM_CAPSULE:
            m = trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[sections, sections])
        elif t == GEOM_SPHERE:
            m = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
        elif t == GEOM_BOX:
            m = trimesh.creation.box(extents=2.0 * size)
        else:
            raise ValueError(f"{art.name}: unknown geom type {t}")
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(art.geom_quat[g])
        T[:3, 3] = art.geom_pos[g]
        m.apply_transform(T)
        parts[int(art.geom_body[g])].append(m)
    out = []
    for ms in parts:
        if not ms:
            out.append(None)
            continue
        m = trimesh.util.concatenate(ms) if len(ms) > 1 else ms[0]
        out.append((np.asarray(m.vertices, dtype=np.float32), np.asarray(m.vertex_normals, dtype=np.float32),
                    np.asarray(m.faces, dtype=np.uint32)))
    return out


def local_frames(art: Articulation, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """per frame and body the rotation relative to the parent body (x, y, z, w) and the
    translation in the parent's frame (the root's: in the world): (nf, nb, 4), (nf, nb, 3)"""
    from ..motion.retarget import character_clip

    clip = character_clip(art, np.atleast_2d(q), 1.0)
    return np.array(clip.local_rot), np.array(clip.local_pos)


class _Blob:
    """the binary chunk, its buffer views and accessors"""

    def __init__(self, gltf):
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
            minmax: bool = False) -> int:
        from pygltflib import Accessor, BufferView

        array = np.ascontiguousarray(array)
        while len(self.data) % 4:
            self.data.append(0)
        raw = array.tobytes()
        view = BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw))
        if target is not None:
            view.target = target
        self.data.extend(raw)
        self.gltf.bufferViews.append(view)
        count = array.shape[0]
        acc = Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=component, count=count, type=kind)
        if minmax:
            flat = array.reshape(count, -1)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def write_glb(art: Articulation, q_sim: np.ndarray, path: str | os.PathLike, *, hz: float,
              q_ref: np.ndarray | None = None, reference_offset=(0.0, 1.0, 0.0),
              terrain: tuple[np.ndarray, np.ndarray] | None = None, title: str = "diffwalk") -> Path:
    """Write ``motion.glb``: the character performing ``q_sim`` (nf, nq) and, when given, the
    reference ``q_ref`` (nf, nq) beside it, keyed at ``hz``; written to a temporary file in the
    same directory and renamed into place. Returns the path."""
    from pygltflib import (GLTF2, Animation, AnimationChannel, AnimationChannelTarget, AnimationSampler, Asset,
                           Buffer, Material, Mesh, Node, PbrMetallicRoughness, Primitive, Scene)

    path = Path(path)
    q_sim = np.atleast_2d(np.asarray(q_sim, dtype=float))
    chars = {"simulated": q_sim}
    if q_ref is not None:
        chars["reference"] = np.atleast_2d(np.asarray(q_ref, dtype=float))
    gltf = GLTF2(asset=Asset(version="2.0", generator=f"diffwalk ({title})"))
    gltf.scenes, gltf.nodes, gltf.meshes, gltf.materials = [Scene(nodes=[])], [], [], []
    gltf.accessors, gltf.bufferViews, gltf.animations = [], [], []
    gltf.scene = 0
    blob = _Blob(gltf)
    # shapes: one set of vertex accessors per body, shared by both characters
    geo = []
    for mesh in body_meshes(art):
        if mesh is None:
            geo.append(None)
            continue
        v, n, f = mesh
        idx = f.astype(np.uint16) if len(v) < 65536 else f.astype(np.uint32)
        geo.append((blob.add(v, "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True),
                    blob.add(n, "VEC3", _FLOAT, _ARRAY_BUFFER),
                    blob.add(idx.reshape(-1), "SCALAR", _USHORT if idx.dtype == np.uint16 else _UINT,
                             _ELEMENT_ARRAY_BUFFER)))
    for name, color in COLORS.items():
        gltf.materials.append(Material(name=name, doubleSided=False, pbrMetallicRoughness=PbrMetallicRoughness(
            baseColorFactor=list(color), metallicFactor=0.0, roughnessFactor=0.8)))
    material = {name: k for k, name in enumerate(COLORS)}
    samplers, channels = [], []
    times = None
    for cname, q in chars.items():
        rot, pos = local_frames(art, q)
        # the root body in glTF axes; below it, body frames as they are
        rot[:, 0] = quat_mul(_Q_GLTF_FROM_WORLD, rot[:, 0])
        pos[:, 0] = pos[:, 0] @ GLTF_FROM_WORLD.T
        nf = len(q)
        if times is None or len(times) != nf:
            t_acc = blob.add((np.arange(nf) / hz).astype(np.float32), "SCALAR", _FLOAT, minmax=True)
            times = np.arange(nf)
        group = Node(name=cname, children=[])
        if cname == "reference":
            group.translation = [float(v) for v in GLTF_FROM_WORLD @ np.asarray(reference_offset, dtype=float)]
        gltf.nodes.append(group)
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)
        first = len(gltf.nodes)
        for b in range(art.body_count):
            node = Node(name=PREFIX[cname] + art.body_names[b], children=[],
                        translation=[float(v) for v in pos[0, b]], rotation=[float(v) for v in rot[0, b]])
            if geo[b] is not None:
                gltf.meshes.append(Mesh(name=f"{PREFIX[cname]}{art.body_names[b]}_shapes", primitives=[Primitive(
                    attributes={"POSITION": geo[b][0], "NORMAL": geo[b][1]}, indices=geo[b][2],
                    material=material[cname])]))
                node.mesh = len(gltf.meshes) - 1
            gltf.nodes.append(node)
            parent = int(art.body_parent[b])
            (group if parent < 0 else gltf.nodes[first + parent]).children.append(first + b)
            keys = [("rotation", rot[:, b], "VEC4")]
            if b == 0:
                keys.append(("translation", pos[:, 0], "VEC3"))
            for prop, values, kind in keys:
                out = blob.add(values.astype(np.float32), kind, _FLOAT)
                samplers.append(AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
                channels.append(AnimationChannel(sampler=len(samplers) - 1,
                                                 target=AnimationChannelTarget(node=first + b, path=prop)))
    if terrain is not None:
        tv, tf = terrain
        tv = (np.asarray(tv, dtype=float) @ GLTF_FROM_WORLD.T).astype(np.float32)
        import trimesh

        normals = np.asarray(trimesh.Trimesh(tv, np.asarray(tf), process=False).vertex_normals, dtype=np.float32)
        gltf.meshes.append(Mesh(name="terrain", primitives=[Primitive(
            attributes={"POSITION": blob.add(tv, "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True),
                        "NORMAL": blob.add(normals, "VEC3", _FLOAT, _ARRAY_BUFFER)},
            indices=blob.add(np.asarray(tf, dtype=np.uint32).reshape(-1), "SCALAR", _UINT, _ELEMENT_ARRAY_BUFFER),
            material=material["terrain"])]))
        gltf.nodes.append(Node(name="terrain", mesh=len(gltf.meshes) - 1))
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)
    gltf.animations.append(Animation(name="motion", samplers=samplers, channels=channels))
    while len(blob.data) % 4:
        blob.data.append(0)
    gltf.buffers = [Buffer(byteLength=len(blob.data))]
    gltf.set_binary_blob(bytes(blob.data))
    from ._atomic import atomic_path

    with atomic_path(path) as tmp:
        gltf.save_binary(str(tmp))
    return path


# ----------------------------------------------------------------------------- reading back


def _accessor(gltf, blob: bytes, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    dtype = {_FLOAT: "<f4", _USHORT: "<u2", _UINT: "<u4"}[acc.componentType]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    a = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return a.reshape(acc.count, width) if width > 1 else a


def check_glb(path: str | os.PathLike) -> list[str]:
    """What is wrong with a GLB by the glTF 2.0 rules this writer relies on (none: []): the
    header and chunks, every index in range, buffer views inside the buffer and 4-byte aligned,
    accessors inside their views with the min/max that POSITION and animation inputs need,
    increasing key times, unit quaternions, a node tree without cycles."""
    from pygltflib import GLTF2

    raw = Path(path).read_bytes()
    problems = []
    if len(raw) < 20 or raw[:4] != b"glTF":
        return ["not a GLB (magic)"]
    version, length = struct.unpack("<II", raw[4:12])
    if version != 2 or length != len(raw):
        problems.append(f"header version {version}, length {length} of {len(raw)} bytes")
    try:
        gltf = GLTF2.load_binary(str(path))
        blob = gltf.binary_blob() or b""
    except Exception as e:  # noqa: BLE001
        return problems + [f"unreadable: {type(e).__name__}: {e}"]
    if gltf.asset.version != "2.0":
        problems.append(f"asset.version {gltf.asset.version}")
    if not gltf.buffers or gltf.buffers[0].byteLength > len(blob):
        problems.append("buffer 0 longer than the binary chunk")
    for i, v in enumerate(gltf.bufferViews):
        if (v.byteOffset or 0) % 4 or (v.byteOffset or 0) + v.byteLength > len(blob):
            problems.append(f"bufferView {i} misaligned or outside the buffer")
    size = {_FLOAT: 4, _USHORT: 2, _UINT: 4}
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
    for i, a in enumerate(gltf.accessors):
        if a.bufferView is None or a.bufferView >= len(gltf.bufferViews):
            problems.append(f"accessor {i}: bufferView out of range")
            continue
        need = (a.byteOffset or 0) + a.count * width[a.type] * size[a.componentType]
        if need > gltf.bufferViews[a.bufferView].byteLength:
            problems.append(f"accessor {i} runs past its bufferView")
    if problems:  # the data cannot be read safely
        return problems
    try:
        problems += _check_content(gltf, blob)
    except Exception as e:  # noqa: BLE001 - whatever breaks the reading is a problem of the file
        problems.append(f"unreadable: {type(e).__name__}: {e}")
    return problems


def _check_content(gltf, blob: bytes) -> list[str]:
    problems = []
    for m, mesh in enumerate(gltf.meshes):
        for p in mesh.primitives:
            pa = gltf.accessors[p.attributes.POSITION]
            if pa.min is None or pa.max is None:
                problems.append(f"mesh {m}: POSITION without min/max")
            if p.indices is not None and int(_accessor(gltf, blob, p.indices).max()) >= pa.count:
                problems.append(f"mesh {m}: an index beyond its vertices")
    parent = {}
    for i, n in enumerate(gltf.nodes):
        if n.mesh is not None and n.mesh >= len(gltf.meshes):
            problems.append(f"node {i}: mesh out of range")
        for c in n.children or []:
            if c >= len(gltf.nodes) or c in parent:
                problems.append(f"node {i}: child {c} out of range or with two parents")
            parent[c] = i
    for root in gltf.scenes[gltf.scene or 0].nodes:
        if root in parent:
            problems.append(f"scene root {root} has a parent")
    for anim in gltf.animations:
        for s in anim.samplers:
            t = _accessor(gltf, blob, s.input)
            acc = gltf.accessors[s.input]
            if acc.min is None or acc.max is None or np.any(np.diff(t) <= 0):
                problems.append("animation input without min/max or not increasing")
        for c in anim.channels:
            out = _accessor(gltf, blob, anim.samplers[c.sampler].output)
            if c.target.path == "rotation" and np.max(np.abs(np.linalg.norm(out, axis=1) - 1.0)) > 1e-5:
                problems.append(f"node {c.target.node}: rotation keys are not unit quaternions")
            if len(out) != gltf.accessors[anim.samplers[c.sampler].input].count:
                problems.append(f"node {c.target.node}: {c.target.path} keys and times differ in count")
    return problems


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def read_glb_poses(path: str | os.PathLike) -> dict[str, dict]:
    """The characters of a ``motion.glb`` read back with pygltflib: per character (group node
    name) ``{"times": (nf,), "names": body names, "pos": (nf, nb, 3), "rot": (nf, nb, 3, 3)}``,
    the world frames of its body nodes at every key, in diffwalk's world (Z up)."""
    from pygltflib import GLTF2

    gltf = GLTF2.load_binary(str(path))
    blob = gltf.binary_blob()
    nn = len(gltf.nodes)
    keys: dict[int, dict[str, np.ndarray]] = {}
    times = None
    for anim in gltf.animations:
        for c in anim.channels:
            s = anim.samplers[c.sampler]
            t = _accessor(gltf, blob, s.input).astype(float)
            times = t if times is None else times
            keys.setdefault(c.target.node, {})[c.target.path] = _accessor(gltf, blob, s.output).astype(float)
    nf = 1 if times is None else len(times)
    world_pos = [None] * nn
    world_rot = [None] * nn
    children = {i: list(n.children or []) for i, n in enumerate(gltf.nodes)}

    def visit(i, P, R):
        n = gltf.nodes[i]
        t = keys.get(i, {}).get("translation", np.tile(n.translation or [0.0, 0.0, 0.0], (nf, 1)))
        r = keys.get(i, {}).get("rotation", np.tile(n.rotation or [0.0, 0.0, 0.0, 1.0], (nf, 1)))
        Rl = _quat_matrix(np.asarray(r, dtype=float))
        Pw = P + np.einsum("fij,fj->fi", R, np.asarray(t, dtype=float))
        Rw = R @ Rl
        world_pos[i], world_rot[i] = Pw, Rw
        for c in children[i]:
            visit(c, Pw, Rw)

    for root in gltf.scenes[gltf.scene or 0].nodes:
        visit(root, np.zeros((nf, 3)), np.tile(np.eye(3), (nf, 1, 1)))
    M = GLTF_FROM_WORLD
    out = {}
    for root in gltf.scenes[gltf.scene or 0].nodes:
        group = gltf.nodes[root]
        if group.name not in PREFIX:
            continue
        body_nodes = []

        def collect(i):
            for c in children[i]:
                body_nodes.append(c)
                collect(c)
        collect(root)
        pre = PREFIX[group.name]
        names = [gltf.nodes[i].name[len(pre):] for i in body_nodes]
        pos = np.stack([world_pos[i] @ M for i in body_nodes], axis=1)  # back to Z up: M^T v
        rot = np.stack([np.einsum("ij,fjk->fik", M.T, world_rot[i]) for i in body_nodes], axis=1)
        out[group.name] = {"times": times, "names": names, "pos": pos, "rot": rot}
    return out
