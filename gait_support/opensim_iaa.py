"""OpenSim 4.6 InducedAccelerations (IAA) on a CMC result: the peer we compare the decomposition with.

For tests and benchmarks only; ``opensim`` is imported lazily, in a child process (it writes to
stdout for every frame, resets ``LD_LIBRARY_PATH`` and keeps global logger state — none of which
should reach the caller). What is run, per trial (subject01 of OpenSim's Gait2354 pipeline):

- ``AnalyzeTool`` with a setup XML (OpenSimDocument Version 30000: IAA's constraint set is read in
  the 3.x form ``<rolling_body>calcn_r</rolling_body>``; the 4.x socket form does not connect), the
  model CMC used (``subject01_simbody_adjusted.osim``), CMC's actuator set written here from the
  names of ``Actuation_force.sto`` (residuals FX FY FZ as PointActuators at the pelvis mass centre,
  MX MY MZ as TorqueActuators about ground axes, ``*_reserve`` as CoordinateActuators; optimal
  forces from Actuation_force / controls at equal times: 4 8 4 2 2 2 and 1), CMC's states and
  controls, and the GRF ExternalLoads.
- ``InducedAccelerations`` with one ``RollingOnSurfaceConstraint`` per foot (rolling body calcn_r /
  calcn_l on ground, normal +Y), ``force_threshold`` 15 N (OpenSim compares the norm of the
  external force, not its vertical component), ``report_constraint_reactions`` on.
- What OpenSim does per frame (InducedAccelerations::record): the foot's constraint point is the
  COP of that instant (``setContactPointForInducedAccelerations``), the external forces are
  switched off; then one constrained forward-dynamics solve per contributor: "total", each actuator
  alone (u = 0, gravity off), "gravity" (u = 0, no actuators), "velocity" (u as recorded, no gravity,
  no actuators). The RollingOnSurfaceConstraint is four Simbody constraints: PointInPlane (normal),
  ConstantAngle (no spin about the normal) and two NoSlip1D (tangential). After the "total" solve it
  re-checks its unilateral conditions on the total's multipliers: normal force > 0; tangential
  force <= friction_coefficient x normal (else no-slip off); torque about the normal <=
  contact_radius x friction_coefficient x normal (else the no-spin constraint is off — with the
  defaults 0.5 and 0.01 m that is a 3.5 N m limit at body weight). Those flags then hold for every
  contributor of that frame.

The result: per contributor and foot the vertical GRF it induces (N, upward: the negative of the
foot-side reaction column's Fy), the COM acceleration, and the CPU seconds of the tool's run.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: the shared data, located relative to the repository (never copied into it)
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "opensim_gait2354"
RESIDUAL_OPTIMAL_FORCE = {"FX": 4.0, "FY": 8.0, "FZ": 4.0, "MX": 2.0, "MY": 2.0, "MZ": 2.0}
_AXES = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}


def data_dir() -> Path:
    """The OpenSim data folder: $GAIT_SUPPORT_OPENSIM_DATA or ../shared/data/opensim_gait2354."""
    env = os.environ.get("GAIT_SUPPORT_OPENSIM_DATA")
    return Path(env) if env else DEFAULT_DATA


def opensim_available() -> tuple[bool, str]:
    """(True, version) when the ``opensim`` package imports (in a child process), else (False, why)."""
    try:
        r = subprocess.run([sys.executable, "-c", "import opensim; print(opensim.__version__)"],
                           capture_output=True, text=True, timeout=120,
                           cwd=tempfile.gettempdir())
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"opensim import failed: {e}"
    if r.returncode != 0:
        return False, "the opensim Python package does not import: " + (
            r.stderr.strip().splitlines() or ["?"])[-1]
    return True, r.stdout.strip()


@dataclass
class Trial:
    """The files of one CMC trial (default: subject01 walk1 of the Gait2354 pipeline)."""
    model: Path
    states: Path
    controls: Path
    actuation: Path
    kinematics_q: Path
    kinematics_u: Path
    kinematics_dudt: Path
    grf_xml: Path
    t0: float = 0.83
    t1: float = 1.19
    name: str = "subject01_walk1"

    @classmethod
    def subject01(cls, data: Path | None = None) -> "Trial":
        d = Path(data) if data is not None else data_dir()
        c = d / "reference_cmc"
        return cls(model=d / "subject01_simbody_adjusted.osim",
                   states=c / "subject01_walk1_states.sto",
                   controls=c / "subject01_walk1_controls.sto",
                   actuation=c / "subject01_walk1_Actuation_force.sto",
                   kinematics_q=c / "subject01_walk1_Kinematics_q.sto",
                   kinematics_u=c / "subject01_walk1_Kinematics_u.sto",
                   kinematics_dudt=c / "subject01_walk1_Kinematics_dudt.sto",
                   grf_xml=d / "subject01_walk1_grf.xml")

    def missing(self) -> list[str]:
        return [str(p) for p in (self.model, self.states, self.controls, self.actuation,
                                 self.kinematics_q, self.kinematics_u, self.kinematics_dudt,
                                 self.grf_xml) if not Path(p).exists()]


@dataclass
class IAAResult:
    """OpenSim IAA output: vertical GRF (N, up) induced by each contributor on each foot."""
    times: np.ndarray  # (n,)
    contributors: tuple[str, ...]  # actuator names, then "gravity", "velocity"; "total" apart
    fz: dict  # foot "r"/"l" -> (n, len(contributors)) N
    total: dict  # foot -> (n,) N, the "total" contributor (everything applied at once)
    force: dict  # foot -> (n, len(contributors), 3) N, z-up, all three components
    com_az: np.ndarray  # (n, len(contributors)) m/s², vertical COM acceleration per contributor
    spin_on: dict  # foot -> (n,) bool: the no-spin constraint was on (read back, see read_results)
    slip_on: dict  # foot -> (n,) bool: the no-slip constraints were on (tangential force ≠ 0)
    enforced: dict  # foot -> (n,) bool: the foot's constraint was on (|F| > threshold)
    cpu_seconds: float  # process CPU time of AnalyzeTool.run()
    cpu_seconds_setup: float  # of constructing the tool (model, loads, states)
    wall_seconds: float
    frames: int  # records written (rows of the output)
    settings: dict = field(default_factory=dict)
    workdir: str = ""

    @property
    def cpu_per_frame(self) -> float:
        return self.cpu_seconds / max(self.frames, 1)

    def column(self, name: str) -> int:
        return self.contributors.index(name)


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------
def _pelvis_mass_center(osim_path: Path) -> str:
    from .opensim_model import _Doc
    doc = _Doc(Path(osim_path))
    for b in doc.root.iter("Body"):
        if b.name == "pelvis":
            mc = b.find("mass_center")
            if mc is not None:
                return " ".join(mc.text.split())
    return "0 0 0"


def write_actuators(path: Path, trial: Trial, residuals: str = "cmc") -> Path:
    """CMC's actuator set for the non-muscle columns of Actuation_force.sto.

    residuals "cmc": FX FY FZ PointActuators at the pelvis mass centre (force along ground axes),
    MX MY MZ TorqueActuators pelvis/ground about ground axes, as CMC's gait2354 actuator file;
    "coordinate": FX.. MZ as CoordinateActuators on the pelvis coordinates our model maps them to
    (pelvis_tx/_ty/_tz, pelvis_list/_rotation/_tilt), to isolate that approximation."""
    from .opensim_data import read_storage
    st = read_storage(trial.actuation)
    muscles = _muscle_names(trial.model)
    pelvis_com = _pelvis_mass_center(trial.model)
    coord_of = {"FX": "pelvis_tx", "FY": "pelvis_ty", "FZ": "pelvis_tz",
                "MX": "pelvis_list", "MY": "pelvis_rotation", "MZ": "pelvis_tilt"}
    objs = []
    for n in st.columns:
        if n in muscles:
            continue
        lim = "<min_control>-Inf</min_control><max_control>Inf</max_control>"
        if n in RESIDUAL_OPTIMAL_FORCE and residuals == "cmc":
            opt = RESIDUAL_OPTIMAL_FORCE[n]
            ax = _AXES[n[1]]
            if n[0] == "F":
                objs.append(f'<PointActuator name="{n}">{lim}<body>pelvis</body>'
                            f'<point>{pelvis_com}</point><point_is_global>false</point_is_global>'
                            f'<direction>{ax}</direction><force_is_global>true</force_is_global>'
                            f'<optimal_force>{opt}</optimal_force></PointActuator>')
            else:
                objs.append(f'<TorqueActuator name="{n}">{lim}<bodyA>pelvis</bodyA>'
                            f'<bodyB>ground</bodyB><torque_is_global>true</torque_is_global>'
                            f'<axis>{ax}</axis><optimal_force>{opt}</optimal_force>'
                            f'</TorqueActuator>')
        else:
            opt = RESIDUAL_OPTIMAL_FORCE.get(n, 1.0)
            coord = coord_of.get(n) or (n[:-len("_reserve")] if n.endswith("_reserve") else n)
            objs.append(f'<CoordinateActuator name="{n}">{lim}<coordinate>{coord}</coordinate>'
                        f'<optimal_force>{opt}</optimal_force></CoordinateActuator>')
    path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
                    '<ForceSet name="cmc_actuators"><objects>\n' + "\n".join(objs)
                    + '\n</objects><groups /></ForceSet>\n</OpenSimDocument>\n')
    return path


def _muscle_names(osim_path: Path) -> set:
    from .opensim_model import _Doc
    doc = _Doc(Path(osim_path))
    return {f.name for f in doc.root.iter() if f.find("GeometryPath") is not None and f.name}


def write_states_subset(path: Path, states: Path, times) -> Path:
    """The rows of a states file at the given times (exact matches), same header form."""
    lines = Path(states).read_text().splitlines()
    end = next(i for i, s in enumerate(lines) if s.strip().lower() == "endheader")
    header, labels, rows = lines[:end + 1], lines[end + 1], lines[end + 2:]
    want = np.asarray(sorted(times), float)
    keep = [r for r in rows if r.strip() and np.min(np.abs(want - float(r.split()[0]))) < 1e-9]
    header = [f"nRows={len(keep)}" if h.lower().startswith("nrows=") else h for h in header]
    path.write_text("\n".join(header + [labels] + keep) + "\n")
    return path


def write_setup(workdir: Path, trial: Trial, *, threshold: float = 15.0,
                friction_coefficient: float = 0.5, contact_radius: float = 0.01,
                residuals: str = "cmc", frames: str = "all", name: str = "iaa") -> Path:
    """AnalyzeTool setup for IAA in ``workdir`` (absolute paths to the trial's files).

    frames "all": every row of CMC's states file in [t0, t1] (522 rows, CMC's integration steps);
    "actuation": only the rows at Actuation_force.sto's times (54), where CMC wrote its forces."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    act = write_actuators(workdir / "cmc_actuators.xml", trial, residuals)
    states = Path(trial.states).resolve()
    if frames == "actuation":
        from .opensim_data import read_storage
        states = write_states_subset(workdir / "states_subset.sto", trial.states,
                                     read_storage(trial.actuation).times)
    elif frames != "all":
        raise ValueError(f"frames: {frames!r} is not 'all' or 'actuation'")
    cons = "".join(
        f'<RollingOnSurfaceConstraint name="{side}_foot"><isDisabled>false</isDisabled>'
        f'<rolling_body>calcn_{side[0]}</rolling_body><surface_body>ground</surface_body>'
        f'<surface_normal>0 1 0</surface_normal><surface_height>0</surface_height>'
        f'<friction_coefficient>{friction_coefficient!r}</friction_coefficient>'
        f'<contact_radius>{contact_radius!r}</contact_radius></RollingOnSurfaceConstraint>'
        for side in ("right", "left"))
    # the ExternalLoads file names its data file relative to itself: keep it where it is
    xml = f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="30000">
<AnalyzeTool name="{name}">
  <model_file>{Path(trial.model).resolve()}</model_file>
  <replace_force_set>false</replace_force_set>
  <force_set_files>{act.resolve()}</force_set_files>
  <results_directory>{(workdir / "results").resolve()}</results_directory>
  <output_precision>16</output_precision>
  <initial_time>{trial.t0!r}</initial_time>
  <final_time>{trial.t1!r}</final_time>
  <solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
  <AnalysisSet name="Analyses"><objects>
    <InducedAccelerations name="IAA">
      <on>true</on>
      <start_time>{trial.t0!r}</start_time>
      <end_time>{trial.t1!r}</end_time>
      <step_interval>1</step_interval>
      <in_degrees>false</in_degrees>
      <coordinate_names></coordinate_names>
      <body_names>center_of_mass</body_names>
      <ConstraintSet><objects>{cons}</objects><groups /></ConstraintSet>
      <force_threshold>{threshold!r}</force_threshold>
      <compute_potentials_only>false</compute_potentials_only>
      <report_constraint_reactions>true</report_constraint_reactions>
    </InducedAccelerations>
  </objects><groups /></AnalysisSet>
  <ControllerSet name="Controllers"><objects>
    <ControlSetController name="cmc_controls"><controls_file>{Path(trial.controls).resolve()}</controls_file></ControlSetController>
  </objects><groups /></ControllerSet>
  <external_loads_file>{Path(trial.grf_xml).resolve()}</external_loads_file>
  <states_file>{states.resolve()}</states_file>
  <lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
</AnalyzeTool>
</OpenSimDocument>
"""
    setup = workdir / f"{name}_setup.xml"
    setup.write_text(xml)
    return setup


# --------------------------------------------------------------------------------------------
# Running (child process) and reading the results
# --------------------------------------------------------------------------------------------
def _child(setup: str, out_json: str) -> int:
    """In the child: construct and run the AnalyzeTool, timing it; stdout goes to a log file."""
    import opensim as osim
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    c0, w0 = time.process_time(), time.perf_counter()
    tool = osim.AnalyzeTool(setup)
    c1 = time.process_time()
    tool.run()
    c2, w2 = time.process_time(), time.perf_counter()
    Path(out_json).write_text(json.dumps({"cpu_setup": c1 - c0, "cpu_run": c2 - c1,
                                          "wall": w2 - w0, "version": osim.__version__}))
    return 0


def run_setup(setup: Path, timeout: float = 3600.0) -> dict:
    """Run one AnalyzeTool setup in a child process; returns its timing JSON."""
    setup = Path(setup).resolve()
    wd = setup.parent
    out = wd / "timing.json"
    log = wd / "opensim_stdout.log"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    with open(log, "w") as fo:
        r = subprocess.run([sys.executable, "-m", "gait_support.opensim_iaa", str(setup), str(out)],
                           stdout=fo, stderr=subprocess.STDOUT, cwd=wd, env=env, timeout=timeout)
    if r.returncode != 0 or not out.exists():
        tail = log.read_text(errors="replace").strip().splitlines()[-8:]
        raise RuntimeError(f"OpenSim AnalyzeTool failed (exit {r.returncode}); {log}:\n"
                           + "\n".join(tail))
    return json.loads(out.read_text())


def run_iaa(trial: Trial | None = None, workdir: Path | None = None, **setup_kw) -> IAAResult:
    """Write the inputs, run OpenSim IAA, read its results (see :func:`write_setup` for the
    keywords: threshold, friction_coefficient, contact_radius, residuals, frames)."""
    trial = trial or Trial.subject01()
    miss = trial.missing()
    if miss:
        raise FileNotFoundError(f"OpenSim trial files missing: {miss[:3]}")
    tmp = None
    if workdir is None:
        tmp = tempfile.mkdtemp(prefix="gait_support_iaa_")
        workdir = Path(tmp)
    setup = write_setup(Path(workdir), trial, **setup_kw)
    timing = run_setup(setup)
    res = read_results(Path(workdir) / "results", "iaa", grf_xml=trial.grf_xml)
    res.cpu_seconds, res.cpu_seconds_setup = timing["cpu_run"], timing["cpu_setup"]
    res.wall_seconds = timing["wall"]
    res.settings = dict(setup_kw, opensim=timing.get("version", ""), setup=str(setup))
    res.workdir = str(workdir)
    return res


def read_results(results_dir: Path, name: str = "iaa", grf_xml: Path | None = None) -> IAAResult:
    """Parse ``<name>_IAA_induced_constraint_reactions.sto`` and ``<name>_IAA_center_of_mass.sto``.

    Reaction columns are ``<contributor>_<constraint>_<body>_<F|M><x|y|z>``; the foot side carries
    minus the force the ground applies, so the GRF is −(foot column), rotated to z-up.
    With the GRF (``grf_xml``) the no-spin constraint's state is read back: the ground-side moment
    about the vertical through the COP, M_y − (COP × F)_y, is the constraint's torque; it is zero
    for every contributor exactly when OpenSim switched the constraint off."""
    from .opensim_data import read_storage
    from .opensim_model import GROUND_ROTATION
    results_dir = Path(results_dir)
    rx = read_storage(results_dir / f"{name}_IAA_induced_constraint_reactions.sto")
    com = read_storage(results_dir / f"{name}_IAA_center_of_mass.sto")
    times = rx.times
    cols = rx.columns
    feet = {"r": "right_foot", "l": "left_foot"}
    suffix = {}
    for f, cname in feet.items():
        key = f"_{cname}_calcn_{f}_Fx"
        suffix[f] = [c[:-len(key)] for c in cols if c.endswith(key)]
    contribs = suffix["r"]
    if not contribs or contribs != suffix["l"]:
        raise RuntimeError(f"{results_dir}: unexpected reaction columns {cols[:8]}")
    names = tuple(c for c in contribs if c != "total")
    fz, force, total, spin, slip = {}, {}, {}, {}, {}
    for f, cname in feet.items():
        F = np.stack([np.column_stack([rx.column(f"{c}_{cname}_calcn_{f}_F{a}") for a in "xyz"])
                      for c in contribs], axis=1)  # (n, k, 3) osim frame, foot side
        G = -F @ GROUND_ROTATION.T  # the ground's force on the foot, z-up
        it = contribs.index("total")
        total[f] = G[:, it, 2].copy()
        keep = [i for i, c in enumerate(contribs) if c != "total"]
        force[f] = G[:, keep]
        fz[f] = G[:, keep, 2].copy()
        slip[f] = np.max(np.abs(F[:, :, [0, 2]]), axis=(1, 2)) > 1e-6
        spin[f] = np.zeros(len(times), dtype=bool)
        if grf_xml is not None:
            from .opensim_data import read_external_loads
            cop = read_external_loads(grf_xml).at(times).foot(f).point @ GROUND_ROTATION
            ty = []
            for c in contribs:
                Fg = np.column_stack([rx.column(f"{c}_{cname}_ground_F{a}") for a in "xyz"])
                My = rx.column(f"{c}_{cname}_ground_My")
                ty.append(My - np.cross(cop, Fg)[:, 1])
            spin[f] = np.max(np.abs(np.array(ty)), axis=0) > 1e-2  # N m
    com_cols = [f"{c}_Y" for c in names]
    com_az = np.column_stack([com.column(c) for c in com_cols]) if all(
        c in com.columns for c in com_cols) else np.full((len(com.times), len(names)), np.nan)
    if len(com.times) != len(times) or np.max(np.abs(com.times - times)) > 1e-9:
        com_az = np.column_stack([np.interp(times, com.times, com_az[:, j])
                                  for j in range(com_az.shape[1])])
    enforced = {f: np.abs(total[f]) > 0 for f in feet}
    return IAAResult(times=times, contributors=names, fz=fz, total=total, force=force,
                     com_az=com_az, spin_on=spin, slip_on=slip, enforced=enforced, cpu_seconds=float("nan"),
                     cpu_seconds_setup=float("nan"), wall_seconds=float("nan"), frames=len(times))


if __name__ == "__main__":  # the child process of run_setup
    sys.exit(_child(sys.argv[1], sys.argv[2]))
