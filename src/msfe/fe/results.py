"""HDF5 results: every converged increment appended, so a killed run can resume.

Schema (version 1; all arrays float64 unless noted, n = increments written):
  /                attrs: schema=1, msfe_version, model, fingerprint (hash of the model
                   arrays: a resume refuses a file written for another model),
                   n_committed (increments completely written; written last, so rows
                   beyond it, from a run killed mid-write, are discarded on resume)
  /mesh/nodes (nn,3), /mesh/elements (ne,8) int64, /mesh/node_sets/<name>,
  /mesh/element_sets/<name>, /mesh/surfaces/<name> (nf,2), /mesh/node_fields/<name> (nn[,c])
  /dof/p_index (nn,) int64           pressure DOF of each node or -1
  /time (n,)                         total time of each increment, s
  /step (n,) int64                   step index
  /u (n,nn,3)                        nodal displacement, mm
  /p (n,nn)                          nodal pore pressure, MPa (0 where no pressure DOF)
  /reaction (n,nn,4)                 reaction at prescribed DOFs: N for u; for p the fluid
                                     volume (mm^3) leaving through that node in the
                                     increment (the pressure-row residual); 0 elsewhere
  /blocks/<name>/elements (ne_b,)    element ids; attrs material (name), params (its vector)
  /blocks/<name>/stress (n,ne_b,8,6) float32  solid Cauchy stress, Voigt xx,yy,zz,xy,yz,xz, MPa
  /blocks/<name>/strain (n,ne_b,8,6) float32  Green-Lagrange (finite) or small strain
  /blocks/<name>/p (n,ne_b,8) float32         Gauss-point pore pressure
  /blocks/<name>/J (n,ne_b,8) float32         volume ratio
  /interactions/<name>/<key> (n,...) per-increment output of springs, contact, ...
  /rigid/<rp>/u (n,3)                reference-point displacement, mm (msfe.fe.rigid)
  /rigid/<rp>/theta (n,3)            total rotation vector, rad (global components)
  /rigid/<rp>/R (n,3,3)              rotation matrix exp([theta]x)
  /rigid/<rp>/reaction (n,6)         reaction at prescribed RP DOFs: forces N, then the
                                     generalised moments N mm conjugate to theta; 0 at
                                     load-controlled DOFs
  /rigid/<rp>/reaction_moment (n,3)  the spatial reaction moment T(theta)^-T Q, N mm
  /rigid/<rp>/load (n,6)             applied force N and moment N mm (global frame)
  /state0, /state1                   two restart slots written alternately; slot
                                     n_committed % 2 holds the last committed increment:
     x (ndof,)                       full solution vector
     hist/<block> (ne_b,8,nh)        material history (float64)
     inter/<name>/<key>              interaction restart state (e.g. multipliers)
     attrs                           step, t, dt, easy, increment, ceiling (time-step controller)
  /log                               one line per increment (variable-length string):
                                     step, t, dt, iterations, residual norms
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import h5py
import numpy as np

from msfe import __version__

SCHEMA = 1


def fingerprint(system) -> str:
    m = system.model
    h = hashlib.sha1()
    h.update(m.mesh.nodes.tobytes())
    h.update(m.mesh.elements.tobytes())
    for b in system.blocks:
        h.update(b.name.encode())
        h.update(b.params.tobytes())
        h.update(b.pparams.tobytes())
    for s in m.steps:
        h.update(repr((s.t_end, s.dt)).encode())
    for rp in getattr(m, "reference_points", []):
        h.update(repr((rp.name, tuple(rp.position), sorted(rp.points))).encode())
    return h.hexdigest()


class ResultsWriter:
    def __init__(self, path, system, resume: bool = False):
        self.path = Path(path)
        self.system = system
        fp = fingerprint(system)
        self._handles = {}  # path -> h5py object (_get)
        if resume and self.path.exists():
            self.f = h5py.File(self.path, "a")
            if self.f.attrs.get("fingerprint") != fp:
                self.f.close()
                raise ValueError(
                    f"{self.path}: results were written for another model (fingerprint differs); "
                    "resume only with the same model, or start a new results file"
                )
            self._truncate(int(self.f.attrs.get("n_committed", 0)))
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = h5py.File(self.path, "w")
        f = self.f
        f.attrs.update(schema=SCHEMA, msfe_version=__version__, model=system.model.name, fingerprint=fp)
        mesh = system.model.mesh
        g = f.create_group("mesh")
        g["nodes"] = mesh.nodes
        g["elements"] = mesh.elements
        for kind in ("node_sets", "element_sets", "surfaces", "node_fields"):
            gg = g.create_group(kind)
            for k, v in getattr(mesh, kind).items():
                gg[k] = v
        f["dof/p_index"] = system.dofmap.p_index
        nn = mesh.n_nodes
        _ext(f, "time", ())
        _ext(f, "step", (), np.int64)
        _ext(f, "u", (nn, 3))
        _ext(f, "p", (nn,))
        _ext(f, "reaction", (nn, 4))
        for b in system.blocks:
            gb = f.create_group(f"blocks/{b.name}")
            gb["elements"] = b.elements
            gb.attrs.update(material=b.material.name, params=b.params)  # post: fibril strains
            ne = len(b.elements)
            _ext(gb, "stress", (ne, 8, 6), np.float32)
            _ext(gb, "strain", (ne, 8, 6), np.float32)
            _ext(gb, "p", (ne, 8), np.float32)
            _ext(gb, "J", (ne, 8), np.float32)
        if system.rigid is not None:
            for r in system.rigid.rps:
                for k, shp in (("u", (3,)), ("theta", (3,)), ("R", (3, 3)), ("reaction", (6,)),
                               ("reaction_moment", (3,)), ("load", (6,))):
                    _ext(f, f"rigid/{r.name}/{k}", shp)
        f.create_dataset("log", (0,), maxshape=(None,), dtype=h5py.string_dtype())
        f.create_group("state0")
        f.create_group("state1")
        f.attrs["n_committed"] = 0
        f.flush()

    def _series(self):
        f = self.f
        yield from (f[k] for k in ("time", "step", "u", "p", "reaction", "log"))
        for b in self.system.blocks:
            yield from (f[f"blocks/{b.name}/{k}"] for k in ("stress", "strain", "p", "J"))
        for top in ("interactions", "rigid"):
            if top in f:
                for g in f[top].values():
                    yield from g.values()

    def _truncate(self, n: int):
        for ds in self._series():
            if ds.shape[0] > n:
                ds.resize(n, axis=0)

    def _get(self, name: str):
        """The dataset at name, its handle kept: h5py's path lookups (a group walk per
        call, ~100 per increment) cost more than the small rows they find."""
        ds = self._handles.get(name)
        if ds is None:
            ds = self._handles[name] = self.f[name]
        return ds

    def _state(self, st, name: str, value):
        """_overwrite in slot group st, through the handle cache (a recreated dataset,
        after a change of shape, replaces its handle)."""
        key = f"{st.name}/{name}"
        ds = self._handles.get(key)
        if ds is not None and ds.shape == np.shape(value):
            ds[...] = value
            return
        _overwrite(st, name, value)
        self._handles[key] = st[name]

    def append(self, step: int, t: float, x, react_full, gp, hist, controller: dict, log_line: str):
        f = self.f
        s = self.system
        nn = s.model.mesh.n_nodes
        u = x[: 3 * nn].reshape(nn, 3)
        p = np.zeros(nn)
        has = s.dofmap.p_index >= 0
        p[has] = x[s.dofmap.p_index[has]]
        r = np.zeros((nn, 4))
        r[:, :3] = react_full[: 3 * nn].reshape(nn, 3)
        r[has, 3] = react_full[s.dofmap.p_index[has]]
        get = self._get
        _push(get("time"), t)
        _push(get("step"), step)
        _push(get("u"), u)
        _push(get("p"), p)
        _push(get("reaction"), r)
        n_new = int(f.attrs["n_committed"]) + 1
        st = get(f"state{n_new % 2}")  # the slot not holding the committed state
        self._state(st, "x", x)
        for b, g, h in zip(s.blocks, gp, hist, strict=True):
            for k in ("stress", "strain", "p", "J"):
                _push(get(f"blocks/{b.name}/{k}"), g[k])
            self._state(st, f"hist/{b.name}", h)
        for inter in s.interactions:
            if hasattr(inter, "output"):
                for k, v in inter.output(s, x).items():
                    name = f"interactions/{inter.name}/{k}"
                    if name not in self._handles and name not in f:
                        _ext(f, name, np.shape(v))
                        # a contact pair's sides, so that post-processing reads each
                        # surface's pressure from the right series (slave or master)
                        for side in ("slave", "master"):
                            if isinstance(getattr(inter, side, None), str):
                                f[f"interactions/{inter.name}"].attrs[side] = getattr(inter, side)
                    _push(get(name), v)
            if hasattr(inter, "get_state"):
                for k, v in inter.get_state().items():
                    self._state(st, f"inter/{inter.name}/{k}", v)
        if s.rigid is not None:
            self._state(st, "rigid_release", s.rigid.get_state())
            for name, d in s.rigid.output(x, react_full, t).items():
                for k, v in d.items():
                    _push(get(f"rigid/{name}/{k}"), v)
        st.attrs.update(controller)
        _push(get("log"), log_line)
        f.flush()
        f.attrs["n_committed"] = n_new
        f.flush()

    def set_controller(self, **kw):
        """Update the committed slot's controller (e.g. at a step boundary)."""
        self.f[f"state{int(self.f.attrs['n_committed']) % 2}"].attrs.update(kw)
        self.f.flush()

    def last_state(self):
        """(x, hist, controller) of the last written increment, or None."""
        f = self.f
        n = int(f.attrs.get("n_committed", 0))
        if n == 0:
            return None
        st = f[f"state{n % 2}"]
        x = st["x"][()]
        hist = [st[f"hist/{b.name}"][()] for b in self.system.blocks]
        if self.system.rigid is not None and "rigid_release" in st:
            self.system.rigid.set_state(st["rigid_release"][()])
        for inter in self.system.interactions:
            if hasattr(inter, "set_state") and f"inter/{inter.name}" in st:
                g = st[f"inter/{inter.name}"]
                inter.set_state({k: g[k][()] for k in g})
        return x, hist, dict(st.attrs)

    def close(self):
        self._handles = {}
        if self.f:
            self.f.close()
            self.f = None


def _ext(g, name, shape, dtype=np.float64):
    chunks = (1, *shape) if shape else (64,)
    # large rows: byte shuffle + gzip level 1, both standard HDF5 filters that every reader
    # has. On the coarse knee's increments (1.6 MB raw) gzip at its default level 4 took
    # 63 ms per increment for 1.21 MB; shuffle + level 1 takes 43 ms for 1.12 MB
    big = np.prod(shape or (1,)) > 1000
    g.create_dataset(name, (0, *shape), maxshape=(None, *shape), dtype=dtype, chunks=chunks,
                     compression="gzip" if big else None, compression_opts=1 if big else None,
                     shuffle=bool(big))


def _overwrite(g, name, value):
    """Write in place: deleting and recreating would grow the file at every increment."""
    if name in g and g[name].shape == np.shape(value):
        g[name][...] = value
    else:
        if name in g:
            del g[name]
        g[name] = value


def _push(ds, value):
    n = ds.shape[0]
    ds.resize(n + 1, axis=0)
    ds[n] = value


def read_results(path) -> dict:
    """Load a results file into plain arrays (small models; large ones: use h5py directly)."""
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in ("time", "step", "u", "p", "reaction")}
        out["log"] = [s.decode() if isinstance(s, bytes) else s for s in f["log"][()]]
        out["blocks"] = {
            k: {kk: g[kk][()] for kk in g} for k, g in f["blocks"].items()
        }
        out["interactions"] = {
            k: {kk: g[kk][()] for kk in g} for k, g in f.get("interactions", {}).items()
        }
        out["rigid"] = {k: {kk: g[kk][()] for kk in g} for k, g in f.get("rigid", {}).items()}
        out["mesh"] = {k: f["mesh"][k][()] for k in ("nodes", "elements")}
        out["node_sets"] = {k: v[()] for k, v in f["mesh/node_sets"].items()}
    return out


def _beside_writer(out_path: Path):
    """meshio's XDMF TimeSeriesWriter opening its heavy-data file beside the .xdmf.

    meshio (5.3) opens `<stem>.h5` in the working directory while the .xdmf names it by
    bare file name, i.e. relative to the .xdmf's folder: called from elsewhere it left a
    stray .h5 and a broken reference. Opening the file at its full path here (meshio refers
    to it by basename) needs no change of directory, so threads and processes may export
    concurrently."""
    import meshio

    class Writer(meshio.xdmf.TimeSeriesWriter):
        def __enter__(self):
            self.h5_filename = str(self.filename.with_suffix(".h5"))
            self.h5_file = h5py.File(self.h5_filename, "w")
            return self

    return Writer(str(out_path))


def export_xdmf(results_path, out_path, every: int = 1):
    """Write an XDMF time series (u, p, element-mean stress) that opens in ParaView; its
    heavy data goes to out_path with suffix .h5, in the same folder, whatever the cwd."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.with_suffix(".h5").resolve() == Path(results_path).resolve():
        raise ValueError(
            f"{out_path}: the XDMF heavy data would be written to {out_path.with_suffix('.h5')}, "
            "which is the results file itself; choose another name, e.g. <name>_view.xdmf"
        )
    with h5py.File(results_path, "r") as f:
        nodes = f["mesh/nodes"][()]
        elements = f["mesh/elements"][()]
        times = f["time"][()]
        ne = len(elements)
        with _beside_writer(out_path) as w:
            w.write_points_cells(nodes, [("hexahedron", elements)])
            for i in range(0, len(times), every):
                sig = np.zeros((ne, 6))
                for g in f["blocks"].values():
                    sig[g["elements"][()]] = g["stress"][i].mean(axis=1)
                w.write_data(
                    float(times[i]),
                    point_data={"u": f["u"][i], "p": f["p"][i]},
                    cell_data={"stress": [sig]},
                )
    return Path(out_path)
