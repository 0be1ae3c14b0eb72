"""Native (C) engine plugin ``srm.hysteresis`` of the hysteretic joint element.

``srm_hysteresis.c`` is the plugin; ``build.py`` compiles it (run by ``setup.py`` at install time)
and checks a built one; ``srm.twin.plugin`` loads it and declares it in models.
"""
