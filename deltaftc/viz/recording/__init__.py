"""Rerun recordings of fault episodes (``recording.rrd``).

`write_recording` writes one ``.rrd`` for an episode with every controller in its own entity
subtree, so they can be compared in one viewer.  Everything per control step goes through
``send_columns`` (one call per entity), on the timeline ``sim_time`` (seconds).  Layout::

    /scenario                                TextDocument: scenario, fault, per-controller summary
    /<ctrl>/world                            static Transform3D: the controller's sideways offset in 3D
    /<ctrl>/world/robot/<body>               Transform3D per step: MuJoCo body pose (xpos, xquat)
    /<ctrl>/world/robot/<body>/<geom>        static Transform3D (geom in body, as in the MJCF) + Mesh3D
    /<ctrl>/world/path, waypoints            desired platform path (LineStrips3D), accuracy points
    /<ctrl>/world/obstacles/<i>[/margin]     obstacles and their safety margins (scenarios in "obstacles" mode)
    /<ctrl>/world/trail                      platform position per step (Points3D; shown up to the cursor)
    /<ctrl>/world/label                      controller name and fault state above the robot (at events)
    /<ctrl>/joint/{q,q_d}                    slider positions, true and desired [m]
    /<ctrl>/joint/error                      q_d - q [mm]
    /<ctrl>/task/{error,error_norm}          p_d - p and |p_d - p| [mm]
    /<ctrl>/force/{tau_cmd,tau_sat,tau_applied,limit}   commanded, saturated, applied force, +-saturation [N]
    /<ctrl>/fault/{true,estimate}            true fault + disturbance vs the observer's M z_hat [N]
    /<ctrl>/residual/{value,threshold}       filtered residual vs +-threshold [N]
    /<ctrl>/velocity/{true,estimate}         slider velocity: MuJoCo vs observer [m/s]
    /<ctrl>/sensor/{q_meas,q_used}           encoder reading and the value the loop used (reconstructed) [m]
    /<ctrl>/sensor/enc_error/{raw,used}      q_meas - q and q_used - q [mm]
    /<ctrl>/sensor/kin/{residual,threshold}  kinematic residual q_meas - IK(p_cam) vs +-kin_threshold [mm]
                                             (the sensor/ subtree only with sensor faults or a camera)
    /events                                  TextLog: the declared fault onsets (actuator and sensor), once
    /<ctrl>/events                           TextLog: detection, isolation, sensor faults isolated, accommodation
    /<ctrl>/status, /<ctrl>/sensor_status    StateChange: actuator and sensor fault state lanes
    /<ctrl>/markers/<plot>/<event>           vertical event markers drawn in the plots
    /<ctrl>/video                            the rendered MP4 (AssetVideo + VideoFrameReference), when given

Multi-channel series are one entity with three scalars per row (channels 1..3).  A blueprint
is sent with the recording: the 3D view, the controllers' task error, the fault estimate, the
residuals, the forces, the fault-state lanes and the event log on one screen, with a tab per
controller for the remaining plots.

Modules: `write` (write_recording), `robot` (meshes, body poses), `scene` (working plane,
obstacles, label), `series` (plots, event log, lanes, markers, video), `events` (the fault
timeline's text and colours), `columns` (the time index and column writer), `blueprint`
(layout), `summary` (the summary document), `viewer` (opening a file).
"""

from deltaftc.viz.recording.blueprint import build_blueprint
from deltaftc.viz.recording.columns import TIMELINE, time_column
from deltaftc.viz.recording.events import event_text
from deltaftc.viz.recording.robot import GeomVisual, body_poses, load_stl_triangles, robot_visuals
from deltaftc.viz.recording.viewer import check_recording, open_recording, rerun_command
from deltaftc.viz.recording.write import APPLICATION_ID, ROBOT_SPACING, write_recording

__all__ = [
    "APPLICATION_ID",
    "ROBOT_SPACING",
    "TIMELINE",
    "GeomVisual",
    "body_poses",
    "build_blueprint",
    "check_recording",
    "event_text",
    "load_stl_triangles",
    "open_recording",
    "rerun_command",
    "robot_visuals",
    "time_column",
    "write_recording",
]
