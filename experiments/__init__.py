"""Headless experiment scripts behind the ``srm`` command, and the calibration notebook."""
