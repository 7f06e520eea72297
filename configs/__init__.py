"""The configuration files that ship with myoarm (package data: arm/, env/, motion/, hardware/).

Read them by name with `myoarm.host.config` (or `myoarm configs`); this module has no code.
"""
