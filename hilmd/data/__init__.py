"""Data: DRAMA raw -> DRAMA-ROLISP, the synthetic DRAMA-format benchmark, frame loading, DataModules.

* ``hilmd.data.drama``: ``python -m hilmd.data.drama build-rolisp --drama-root RAW --out DIR``
* ``hilmd.data.rolisp``: ROLISP loading / validation, ``python -m hilmd.data.rolisp stats FILE``
* ``hilmd.data.synthetic``: ``python -m hilmd.data.synthetic --out RAW --clips N --seed S``
* ``hilmd.data.frames``: OpenCV clip / HR-frame loading
* DataModules (``data.class_path``): :class:`DramaRolispDataModule`, :class:`ShikraRDDataModule`,
  :class:`TrajectoryQADataModule`, :class:`ClipFolderDataModule` (your own clips, ``hilmd.data.clips``)
"""

__all__ = ["DramaRolispDataModule", "ShikraRDDataModule", "TrajectoryQADataModule", "ClipFolderDataModule"]


def __getattr__(name):  # lazy: `python -m hilmd.data.rolisp` must not import torch / lightning
    if name == "DramaRolispDataModule":
        from hilmd.data.datamodule import DramaRolispDataModule

        return DramaRolispDataModule
    if name == "ShikraRDDataModule":
        from hilmd.data.shikra import ShikraRDDataModule

        return ShikraRDDataModule
    if name == "TrajectoryQADataModule":
        from hilmd.data.trajectory import TrajectoryQADataModule

        return TrajectoryQADataModule
    if name == "ClipFolderDataModule":
        from hilmd.data.clips import ClipFolderDataModule

        return ClipFolderDataModule
    raise AttributeError(name)
