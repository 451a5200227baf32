"""Make the small body mesh of the planning examples, examples/torso.stl (docs/planning.md):
an ellipsoidal "torso", semi-axes 18 x 13 x 10 cm (x: head to foot, y: left to right, z: up),
a trimesh icosphere of 3 subdivisions (1280 faces) scaled to them, centre at the origin of the
patient frame, written as binary STL. Run: python tools/make_torso.py examples/torso.stl
(default OUT: torso.stl in the current folder)."""

import sys

import trimesh

m = trimesh.creation.icosphere(subdivisions=3)
m.apply_scale([0.18, 0.13, 0.10])
out = sys.argv[1] if len(sys.argv) > 1 else "torso.stl"
m.export(out)
print(f"wrote {out}: {len(m.faces)} faces, watertight {m.is_watertight}, "
      f"volume {m.volume * 1e3:.2f} L")
