"""Built-in model files (TOML), listed by nmsim.models.BUILTIN_MODELS."""


def motion_path(name: str) -> str:
    """The path of the motion file ``name`` shipped in ``motions/`` (package
    data, see its README.md: OpenSim's arm26 example motions).

    >>> from pathlib import Path
    >>> Path(motion_path("arm26_InverseKinematics.mot")).is_file()
    True
    """
    from importlib.resources import files

    return str(files(__name__).joinpath("motions", name))
