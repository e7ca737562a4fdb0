"""The output paths the commands write, checked before any work starts."""

from __future__ import annotations

from pathlib import Path

from vbi_common.errors import InputError


def output_path(text: str, suffix: str, option: str = "--plot") -> Path:
    """The file ``option`` names, with ``suffix``, in a writable folder (:func:`vbi_common.files.check_output_file`)."""
    from vbi_common.files import check_output_file

    return check_output_file(text, suffix, option)


def output_folder(text: str, option: str = "--out") -> Path:
    """The folder ``option`` names: an existing directory or a new one in a writable parent.

    Raises
    ------
    InputError
        If ``text`` is empty, names something other than a directory, or its folder is not writable.
    """
    from vbi_common.files import check_output_folder

    if not text:
        raise InputError(f"{option}: must name a folder, got ''")
    folder = Path(text)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option}: {text!r} exists and is not a directory")
    check_output_folder(folder if folder.is_dir() else folder.parent, option)
    return folder
