"""Eye-to-hand calibration of the torso camera: ``T_base_camera`` from a board on the gripper.

    python -m calibration.handeye --config configs/sim.yaml --poses 20 --out calibration/handeye_twin.yaml
    python -m calibration.handeye --config configs/sim.yaml --poses 30 --sweep 10,20,30
    python -m calibration.handeye --config configs/real.yaml --poses 20 --out calibration/handeye_real.yaml

The procedure, the same on the real Baxter and in the twin (it only uses the ``Driver`` verbs):

1. Sample board poses in front of the camera (depth, image position, tilt, roll), turn them into
   TCP poses with the nominal bracket, keep those the IK reaches.
2. Visit them along straight TCP lines (IK at Cartesian waypoints, ``plan_path``), hold still,
   read ``tcp_pose`` and ``capture`` a colour frame.
3. Detect the ChArUco board (``calibration.target``) and solve its pose with the intrinsics;
   poses where it is not detected are skipped and counted.
4. Solve the eye-to-hand problem for the two unknowns, ``T_base_camera`` and ``T_tcp_target``
   (OpenCV's robot-world/hand-eye solver, or its hand-eye solver with inverted robot poses),
   then refine both by least squares over every corner's reprojection error.
5. Write ``T_base_camera`` in the format ``twin.config.load_extrinsics`` reads, with the method,
   date, per-pose residuals and the estimated mount.

Only building the board into the robot model (and optional image / encoder noise) is twin-specific;
see ``open_rig``.
"""
# The command line only: the procedure lives in calibration.poses (step 1), calibration.collect
# (2-3), calibration.solve (4-5) and calibration.rig (the twin-specific part); the docstring
# above is the --help text.
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from calibration.collect import arm_kinematics, collect
from calibration.errors import CalibrationError, InsufficientPosesError
from calibration.poses import plan_poses
from calibration.rig import ObservationNoise, open_rig
from calibration.solve import METHODS, solve, transform_error, write_result
from calibration.target import DEFAULT_TARGET
from twin.config import ConfigError, SetupConfig
from twin.drivers.base import DriverError
from twin.ros import RosError


def _repo_relative(path) -> str:
    """``path`` relative to the repository root (as result files record it), else absolute."""
    from twin.paths import ROOT

    p = Path(path).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def build_parser() -> argparse.ArgumentParser:
    """The command line's flags (``python -m calibration.handeye --help``)."""
    p = argparse.ArgumentParser(prog="python -m calibration.handeye", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="setup file (default configs/sim.yaml)")
    p.add_argument("--poses", type=int, default=20, help="number of poses to visit (default 20)")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (default calibration/handeye_<driver type>.yaml)")
    p.add_argument("--method", choices=sorted(METHODS), default="shah", help="closed-form solver")
    p.add_argument("--no-refine", action="store_true", help="skip the reprojection refinement")
    p.add_argument("--min-poses", type=int, default=4, help="fewest usable poses to solve (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose sampling and the twin's noise")
    p.add_argument("--speed", type=float, default=0.5, help="fraction of the driver's speed (default 0.5)")
    p.add_argument("--sweep", default=None,
                   help="also solve with the first K poses (draw order) for each K in this comma list "
                        "and print the errors (twin: against the truth)")
    g = p.add_argument_group("twin only")
    g.add_argument("--image-noise", type=float, default=2.0, help="grey levels (default 2.0; 0 = off)")
    g.add_argument("--blur", type=float, default=0.7, help="Gaussian blur sigma, px (default 0.7; 0 = off)")
    g.add_argument("--tcp-noise", type=float, nargs=2, default=(0.2, 0.02), metavar=("MM", "DEG"),
                   help="reported TCP pose noise per axis (default 0.2 mm 0.02 deg)")
    g.add_argument("--mount-error", type=float, nargs=2, default=(3.0, 1.5), metavar=("MM", "DEG"),
                   help="how far the twin's bracket is from its design (default 3 mm 1.5 deg)")
    return p


def main(argv=None) -> int:
    """Plan, collect, solve and write the result file.

    Returns:
        the exit status: 0 written, 1 too few usable poses, 2 the setup file is invalid.
    """
    args = build_parser().parse_args(argv)
    try:
        setup = SetupConfig.from_yaml(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    target = DEFAULT_TARGET
    out = args.out or Path(__file__).resolve().parent / f"handeye_{setup.driver.type}.yaml"
    arm = setup.driver.arm
    intr, _ = setup.intrinsics()
    try:
        rig = open_rig(setup, rng, target, (args.mount_error[0] / 1000, args.mount_error[1]))
    except (ConfigError, DriverError, RosError) as exc:   # ROS missing, the robot unreachable, ...
        print(f"error: {exc}", file=sys.stderr)
        return 2
    twin = rig.world is not None
    noise = ObservationNoise(args.image_noise, args.blur, args.tcp_noise[0] / 1000, args.tcp_noise[1]) \
        if twin else None
    try:
        cfg = rig.driver.arm_config(arm)
        kin = arm_kinematics(rig.driver, arm)
        poses, unreachable = plan_poses(args.poses, kin, setup.extrinsics().matrix, intr, rng, target,
                                        workspace=setup.workspace)
        print(f"planned {len(poses)} poses ({unreachable} draws unreachable)")
        col = collect(rig.driver, arm, poses, target, speed_scale=rig.driver.speed_scale * args.speed,
                      noise=noise, rng=rng, log=print)
    finally:
        rig.close()
    intr_used = col.intrinsics or intr
    try:
        res = solve(col.samples, intr_used, args.method, not args.no_refine, args.min_poses, target,
                    col.skipped, col.attempted)
    except InsufficientPosesError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    res.poses_unreachable = unreachable
    meta = res.metadata(cfg.tcp_link, target)
    meta["driver"] = setup.driver.type
    meta["config"] = _repo_relative(setup.source)
    meta["intrinsics"] = _repo_relative(setup.camera.intrinsics)
    if twin:
        et, er = transform_error(res.T_base_camera, rig.T_base_camera_true)
        mt, mr = transform_error(res.T_tcp_target, rig.T_tcp_target_true)
        meta["twin"] = {"truth": _repo_relative(setup.camera.true_extrinsics or setup.camera.extrinsics),
                        "T_base_camera_error_mm": round(et, 4), "T_base_camera_error_deg": round(er, 5),
                        "T_tcp_target_error_mm": round(mt, 4), "T_tcp_target_error_deg": round(mr, 5),
                        "noise": noise.to_dict(),
                        "mount_error": {"mm": args.mount_error[0], "deg": args.mount_error[1]},
                        "seed": args.seed}
    write_result(out, res.T_base_camera, meta, args.poses)
    print(f"{res.poses_used} poses used, {res.poses_skipped} skipped, {unreachable} unreachable; "
          f"reprojection RMS {res.reprojection_rms:.3f} px")
    if twin:
        print(f"T_base_camera error vs truth: {et:.3f} mm, {er:.4f} deg "
              f"(T_tcp_target: {mt:.3f} mm, {mr:.4f} deg)")
    if args.sweep:
        _sweep(args, col.samples, intr_used, target, rig.T_base_camera_true if twin else None,
               res.T_base_camera)
    print(f"wrote {out}")
    return 0


def _sweep(args, samples, intr, target, T_base_camera_true, T_base_camera_full) -> None:
    """Print the error of the solution from the first K poses (draw order) for each K of
    ``--sweep``: against the truth in the twin, against the full solution on the real robot."""
    ks = [int(k) for k in args.sweep.split(",")]
    by_draw = sorted(samples, key=lambda s: s.index)
    print("poses  used  error_mm  error_deg")
    for k in ks:
        sub = [s for s in by_draw if s.index < k]
        try:
            r = solve(sub, intr, args.method, not args.no_refine, args.min_poses, target)
        except CalibrationError as exc:
            print(f"{k:5d}  {len(sub):4d}  {exc}")
            continue
        if T_base_camera_true is not None:
            e_t, e_r = transform_error(r.T_base_camera, T_base_camera_true)
            print(f"{k:5d}  {len(sub):4d}  {e_t:8.3f}  {e_r:9.4f}")
        else:
            e_t, e_r = transform_error(r.T_base_camera, T_base_camera_full)
            print(f"{k:5d}  {len(sub):4d}  {e_t:8.3f}  {e_r:9.4f}  (vs the full solution)")


if __name__ == "__main__":
    sys.exit(main())
