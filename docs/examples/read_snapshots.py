"""Reading the snapshots of the first run: the H5MD file with MDAnalysis, the GSD file with
gsd.hoomd and freud, and both through the package's own reader."""

import freud
import gsd.hoomd
import h5py
import MDAnalysis as mda
import numpy as np
from MDAnalysis.analysis.rdf import InterRDF

import granular

# H5MD with MDAnalysis. The file holds no topology, so name the number of spheres; its values
# are in the program's units (diameter = mass = 1): keep MDAnalysis from converting them,
# and from guessing atom types and masses.
with h5py.File("tutorial-run/snapshots.h5md", "r") as f:
    n = f["particles/all/position/value"].shape[1]
u = mda.Universe("tutorial-run/snapshots.h5md", n_atoms=n, convert_units=False, to_guess=())
for ts in u.trajectory:
    T = np.mean(ts.velocities ** 2)  # T = M <v_x^2>, M = 1
    print(f"frame {ts.frame}: t = {ts.time:.4g}, box edge {ts.dimensions[0]:.4g}, T = {T:.4g}")
last = u.trajectory.n_frames - 1
rdf = InterRDF(u.atoms, u.atoms, nbins=40, range=(0.5, 4.5), exclusion_block=(1, 1)).run(start=last)
print(f"MDAnalysis: g(r) at the last frame, just beyond contact: {rdf.results.rdf[5]:.3f}")

# GSD with gsd.hoomd: positions in HOOMD's box [-L/2, L/2), spins as per-particle log data
with gsd.hoomd.open("tutorial-run/snapshots.gsd") as trajectory:
    frame = trajectory[-1]
    print(f"{len(trajectory)} GSD frames; the last at step {frame.configuration.step} "
          f"(collisions), t = {frame.log['granular/time'][0]:.4g}")
    w = frame.log["particles/angular_velocity"]
    inertia = frame.particles.moment_inertia[0, 0]
    print(f"R = I <w_x^2> = {inertia * np.mean(w ** 2):.4g}")
    # freud takes the GSD box and positions as they are
    box = freud.box.Box.from_box(frame.configuration.box)
    g = freud.density.RDF(bins=40, r_max=4.5, r_min=0.5).compute(system=(box, frame.particles.position))
    print(f"freud: g(r) at the last frame, just beyond contact: {g.rdf[5]:.3f}")

# both files through the package's reader: the same frames (the GSD file in single precision)
h5md = granular.read_snapshots("tutorial-run/snapshots.h5md")
gsd_frames = granular.read_snapshots("tutorial-run/snapshots.gsd")
print(f"{len(h5md)} frames in each; largest velocity difference "
      f"{np.max(np.abs(h5md.velocity - gsd_frames.velocity)):.2g}")
