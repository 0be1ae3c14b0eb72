"""The SRM digital twin: MJCF model, hysteretic element, pneumatics, CC reduction, sensors."""
