"""Native (C) engine plugin ``srm.hysteresis`` of the hysteretic joint element.

``srm_hysteresis.c`` is the plugin, ``build.py`` compiles it against the installed mujoco wheel, and
``srm.twin.plugin`` loads it and declares it in models.
"""
