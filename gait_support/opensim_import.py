"""OpenSim recordings to gait states: model, coordinates, muscle/actuator forces and force plates.

``gait-support import-opensim MODEL.osim --kinematics IK.mot [--forces Actuation_force.sto]
[--grf GRF.xml] --output trial.mcap`` writes a bag of GaitState that the replay node and the
batch tool take. q̇ and q̈ come from smoothing-spline differentiation of q (or from speed and
acceleration files); forces are interpolated linearly to the kinematics' times; the force plates'
loads (force, centre of pressure, free torque per foot) are resampled the same way.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .state import GaitState


def import_trial(osim, kinematics, *, forces=None, grf=None, speeds=None, accelerations=None,
                 start=None, end=None, rate=None, cutoff_hz=6.0):
    """(model, states) of an OpenSim trial. Times: the kinematics file's (or ``rate`` Hz), cut to
    [start, end] and to the span of the forces and the force plates when given."""
    from .opensim_data import read_actuation, read_external_loads, read_kinematics
    from .opensim_model import load_osim

    model = load_osim(osim, actuators=forces)
    kin = read_kinematics(kinematics, model, speeds=speeds, accelerations=accelerations,
                          cutoff_hz=cutoff_hz)
    act = read_actuation(forces, model) if forces else None
    loads = read_external_loads(grf) if grf else None
    lo, hi = kin.times[0], kin.times[-1]
    for src in (act, loads):
        if src is not None:
            lo, hi = max(lo, src.times[0]), min(hi, src.times[-1])
    if start is not None:
        lo = max(lo, float(start))
    if end is not None:
        hi = min(hi, float(end))
    if not hi > lo:
        raise InputError(f"{kinematics}: no common time span of kinematics, forces and force "
                         f"plates in the window asked for ({lo:.4f}..{hi:.4f} s)")
    if rate:
        times = np.arange(lo, hi + 1e-12, 1.0 / float(rate))
    else:
        times = kin.times[(kin.times >= lo - 1e-12) & (kin.times <= hi + 1e-12)]
    k = kin.at(times)
    a = act.at(times) if act is not None else None
    g = loads.at(times) if loads is not None else None
    name = Path(osim).name
    states = []
    for i, t in enumerate(times):
        feet = {}
        if g is not None:
            for f in g.forces:
                if f.foot not in ("r", "l"):
                    continue
                feet[f.foot] = (f.body, f.force[i], f.point[i], f.torque[i])
        fn = tuple(sorted(feet))
        states.append(GaitState(
            time=float(t), coordinate_names=model.coordinates, q=k.q[i], qd=k.qd[i],
            qdd=k.qdd[i],
            muscle_names=a.muscle_names if a is not None else (),
            muscle_forces=a.muscle_forces[i] if a is not None else np.zeros(0),
            actuator_names=a.actuator_names if a is not None else (),
            actuator_forces=a.actuator_forces[i] if a is not None else np.zeros(0),
            foot_names=fn, foot_bodies=tuple(feet[f][0] for f in fn),
            foot_forces=[feet[f][1] for f in fn], foot_cops=[feet[f][2] for f in fn],
            foot_torques=[feet[f][3] for f in fn], model=name,
            body_weight=model.body_weight))
    return model, states


def main_import(a) -> int:
    from . import bag
    model, states = import_trial(a.model, a.kinematics, forces=a.forces, grf=a.grf,
                                 speeds=a.speeds, accelerations=a.accelerations, start=a.start,
                                 end=a.end, rate=a.rate)
    points = getattr(a, "contact", "foot") == "points"
    if points:
        # the seed's contact model on a recording: five points per foot from the trial's COP path,
        # each plate's load split over them (compare_contact.plate_contacts / split_states)
        from .compare_contact import plate_contacts, split_states
        from .errors import InputError
        from .model import write_contacts
        from .opensim_model import with_contacts
        if not a.grf:
            raise InputError("--contact points: the points are placed from and loaded by the "
                             "force plates: give them with --grf")
        pts = plate_contacts(model, states, source=str(a.grf))
        model = with_contacts(model, pts)
        states = split_states(model, states)
        cpath = Path(a.contacts_out or Path(a.output).with_suffix(".contacts.json"))
        write_contacts(cpath, pts, note=f"placed from {Path(a.grf).name}'s right-foot COP path "
                       f"on {Path(a.model).name}")
    n = bag.write_states(a.output, states)
    print(f"{a.output}: {n} gait states of {Path(a.model).name} ({len(model.muscles)} muscles, "
          f"{model.n} coordinates, {len(model.actuators)} actuators), "
          f"{states[0].time:.3f}–{states[-1].time:.3f} s")
    if points:
        print(f"{cpath}: {len(pts)} contact points (use --contacts {cpath} with decompose, "
              f"estimate-forces and run)")
    return 0
