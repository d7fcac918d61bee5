"""The diagnosis event log: what each decision is called, and `push_event`, which writes one.

An event is a row (t, class, component, channel, type) of codes into the names below; the log
is a fixed array (`MAX_EVENTS` rows) both engines write through `push_event`, and
`deltaftc.fdi.diagnosis.Diagnoser.events` reads back as dicts.
"""

from __future__ import annotations

from deltaftc._jit import jitable

EVENT_CLASSES = ("sensor", "actuator", "model")
COMPONENTS = ("encoder", "camera", "actuator", "encoder or camera", "payload")
EVENT_TYPES = (
    "frozen reading",
    "missing samples",
    "no samples",
    "inconsistent position",
    "kinematic residual on several channels",
    "kinematic residual",
    "observer residual",  # actuator: a residual alarm confirmed as an actuator fault (detected)
    "isolated",  # actuator: the channel is named faulty at the end of the isolation window
    "changed",  # actuator: an isolated channel's fault changed (a new fault on the same channel)
    "cleared",  # actuator: an isolated channel's residual is back in its band; sensor: a faulty encoder agrees again
    "released",  # actuator: nothing left to accommodate, the compensation is switched off
    "re-armed",  # actuator: after an isolation, new alarms are new faults
    "suspected mismatch",  # actuator: residual over +-threshold but inside the fault-free band (no alarm)
    "beyond authority",  # actuator: an isolated channel's command stayed beyond the limit: unrecoverable
    "ambiguous kinematic residual",  # sensor: an encoder's and a camera axis's signatures both explain it
    "out of model",  # model: a parameter outside the declared uncertainty explains the residual
    "outside validity",  # actuator: the reading is too far from the reference for the band to hold
)
SENSOR, ACTUATOR, MODEL = 0, 1, 2
ENCODER, CAMERA, ACTUATOR_COMPONENT, ENCODER_OR_CAMERA, PAYLOAD = 0, 1, 2, 3, 4
FROZEN, MISSING, NO_SAMPLES, INCONSISTENT, SEVERAL, KINEMATIC, OBSERVER = range(7)
ISOLATED, CHANGED, CLEARED, RELEASED, REARMED, SUSPECTED, UNRECOVERABLE, AMBIGUOUS, OUT_OF_MODEL, OUTSIDE_VALIDITY = (
    range(7, 17)
)
DETECTION_TYPES = ("observer residual", "changed")  # actuator events that report a (new) fault
SENSOR_END_TYPES = ("cleared",)  # sensor events that report a fault's end, not a fault
NAMING_TYPES = ("isolated", "changed")  # actuator events that name a faulty channel
MAX_EVENTS = 512  # rows of the log; further events are counted, not written


@jitable
def push_event(d, t, cls, component, channel, kind) -> None:
    """Log an event (codes of EVENT_CLASSES, COMPONENTS, EVENT_TYPES; channel 1-based, 0: none) in
    the diagnosis state d; a sensor event also restarts the actuator decision's settle time."""
    s = d.scalars[0]
    n = s["n_events"]
    if n < d.events.shape[0]:
        row = d.events[n]
        row[0], row[1], row[2], row[3], row[4] = t, cls, component, channel, kind
    s["n_events"] = n + 1
    if cls == SENSOR:
        d.act[0]["last_sensor_event"] = t
