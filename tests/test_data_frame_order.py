"""Frame order at the pixel level: a clip whose object moves, loaded by ``ClipLoader``.

The loaded video frames must show the object's positions in time order, and the HR frame must be
the frame ``hr_frame`` names (the keyframe PNG for ``last``), from a frame folder and from a video
file alike. Index-level tests cannot see a loader that reverses or mixes up the decoded frames.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hilmd.data.frames import ClipLoader

N = 7            # frames in the clip
SIZE = 96        # the clip's frames are SIZE x SIZE
SQUARE = 12


def _x(t: int) -> int:
    """Left edge of the object in frame t: it moves right by 10 px per frame."""
    return 6 + 10 * t


def _frame(t: int, keyframe: bool = False) -> np.ndarray:
    img = np.zeros((SIZE, SIZE, 3), np.uint8)
    img[40 : 40 + SQUARE, _x(t) : _x(t) + SQUARE] = 255
    if keyframe:  # the keyframe PNG is the last frame at full quality, marked so that it can be told apart
        img[0:4, 0:4] = (0, 0, 255)
    return img


def _centre_x(img: np.ndarray) -> float:
    """Centroid column (in the image's own pixels, as a fraction of its width) of the bright pixels
    (all three channels high: the keyframe's red marker is excluded); img is 3 x H x W in [0, 1]."""
    bright = (img.min(dim=0).values > 0.5).numpy()
    assert bright.any(), "no object pixels in the frame"
    cols = np.nonzero(bright)[1]
    return (cols.mean() + 0.5) / img.shape[-1]


def _truth(t: int) -> float:
    return (_x(t) + SQUARE / 2) / SIZE


@pytest.fixture
def clip(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    paths = []
    for t in range(N):
        p = folder / f"{t:03d}.png"
        cv2.imwrite(str(p), _frame(t))
        paths.append(p)
    key = tmp_path / "key.png"
    cv2.imwrite(str(key), _frame(N - 1, keyframe=True))
    video = tmp_path / "movie.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (SIZE, SIZE))
    if not writer.isOpened():
        video = None
    else:
        for t in range(N):
            writer.write(_frame(t))
        writer.release()
    return paths, key, video


def _load(loader, clip, source):
    paths, key, video = clip
    if source == "frames":
        return loader.load(None, None, "a", frames=paths)
    if source == "frames+keyframe":
        return loader.load(key, None, "a", frames=paths)
    if video is None:
        pytest.skip("this OpenCV build writes no MJPG .avi")
    return loader.load(key, video, "a")


@pytest.mark.parametrize("source", ["frames", "frames+keyframe", "video+keyframe"])
def test_video_frames_show_the_object_in_time_order(clip, source):
    loader = ClipLoader(video_size=48, num_frames=N, hr_size=64)
    video, _ = _load(loader, clip, source)
    assert video.shape == (N, 3, 48, 48)
    xs = [_centre_x(f) for f in video]
    # each loaded frame t shows the object where frame t drew it (1.5 px of the 48-px frame)
    for t, x in enumerate(xs):
        assert x == pytest.approx(_truth(t), abs=1.5 / 48), (t, xs)
    assert all(a < b for a, b in zip(xs, xs[1:])), xs


@pytest.mark.parametrize("source", ["frames", "frames+keyframe", "video+keyframe"])
def test_subsampled_frames_keep_time_order(clip, source):
    loader = ClipLoader(video_size=48, num_frames=4, hr_size=64)
    video, _ = _load(loader, clip, source)
    want = [0, 2, 4, 6]  # video_indices(7, 4): uniform, first and last included
    xs = [_centre_x(f) for f in video]
    for t, x in zip(want, xs):
        assert x == pytest.approx(_truth(t), abs=1.5 / 48), (want, xs)


@pytest.mark.parametrize(
    "hr_frame, k, frames",
    [("last", 1, [N - 1]), ("first", 1, [0]), ("middle", 1, [(N - 1) // 2]), ("last_third", 3, [4, 5, 6])],
)
@pytest.mark.parametrize("source", ["frames", "frames+keyframe", "video+keyframe"])
def test_hr_frame_is_the_configured_one(clip, source, hr_frame, k, frames):
    loader = ClipLoader(video_size=48, num_frames=3, hr_size=64, hr_frame=hr_frame, num_hr_frames=k)
    _, hr = _load(loader, clip, source)
    assert hr.shape == (k, 3, 64, 64)
    for t, img in zip(frames, hr):
        assert _centre_x(img) == pytest.approx(_truth(t), abs=1.5 / 64), (hr_frame, t)
        # the last frame is the keyframe PNG when there is one (its red marker, top left)
        marked = bool(img[0, 0, 0] > 0.5 and img[2, 0, 0] < 0.2)
        assert marked == (t == N - 1 and source != "frames"), (hr_frame, t, source)
