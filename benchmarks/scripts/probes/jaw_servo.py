"""Probe: the jaws' damping inside their servo (actuator kv) instead of in their joints. With joint damping
(scene.FINGER_KV = 12 N s/m) a jaw whose force limit (the squeeze) is F closes at no more than F / 12 m/s: at 0.5 N,
4 cm/s, so a light squeeze both holds and arrives late. A servo's velocity gain is clipped with the rest of the
motor's force, so a free jaw follows its set-point at any squeeze, and presses with the squeeze once it touches.

    python benchmarks/scripts/probes/jaw_servo.py bands [EPISODES]   # probes/bands.py's low cells, patched
    python benchmarks/scripts/probes/jaw_servo.py context             # `bench context` on the space task, patched
"""
import json
import runpy
import sys

from adaptgrasp.sim import scene

KV = scene.FINGER_KV


def patch() -> None:
    """Every scene built after this call has damping-free finger joints and finger servos with kv = KV."""
    original = scene._add_actuators

    def add_actuators(spec, gripper):
        original(spec, gripper)
        for side in ("left", "right"):
            spec.actuator(f"finger_{side}").set_to_position(kp=scene.FINGER_KP, kv=KV)

    scene.FINGER_KV = 0.0  # the joints' damping (read when the joints are added)
    scene._add_actuators = add_actuators


if __name__ == "__main__":
    patch()
    if sys.argv[1] == "bands":
        sys.argv = ["bands.py", *sys.argv[2:]]
        runpy.run_path("benchmarks/scripts/probes/bands.py", run_name="__main__")
    else:
        from adaptgrasp.sim.context_value import value_of_context

        result = value_of_context("adaptgrasp/GraspLiftSpace-v0", 1000, 300, 30, progress=False)
        print(json.dumps({k: result[k] for k in ("value_of_context", "value_of_context_ci", "aware_success",
                                                  "blind_success", "blind_setting", "reactive_success",
                                                  "aware_min_cell")}))
        print(json.dumps(result["cells"]))
