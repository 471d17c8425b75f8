"""Outputs of a mission: figures and animation (matplotlib), CSV and QGroundControl ``.plan``.

In: a :class:`~jaxavoid.mission.MissionResult` or a scenario. Out: files.
"""
