"""Reliability and security: checkpoints are read as data (a crafted pickle runs nothing), paths named
by records stay inside their root, the LLM judge never sends its key to another host."""

from __future__ import annotations

import json
import pickle
import shutil
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
import torch
from data_helpers import raw_fixtures
from run_helpers import ROOT, fit_smoke

from hilmd.data import DramaRolispDataModule, ShikraRDDataModule, TrajectoryQADataModule
from hilmd.data.drama import DramaFormatError, build_rolisp
from hilmd.data.rolisp import RolispFormatError
from hilmd.data.testing import tiny_text_processor


# -- a crafted checkpoint ---------------------------------------------------------------------------
class _Payload:
    """Unpickled by a full unpickler, it writes the marker file (any code could run there)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def _craft(path: Path, marker: Path) -> Path:
    torch.save({"state_dict": {"w": torch.zeros(1)}, "global_step": 1, "hyper_parameters": {},
                "x": _Payload(marker)}, path)
    return path


def test_crafted_checkpoint_really_runs_code_when_loaded_unsafely(tmp_path):
    """The payload works: a full unpickler runs it (so the tests below can fail)."""
    marker = tmp_path / "marker"
    torch.load(_craft(tmp_path / "evil.ckpt", marker), weights_only=False)
    assert marker.read_text() == "pwned"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sec")
    mp = pytest.MonkeyPatch()
    try:
        _, run = fit_smoke(tmp, mp)
    finally:
        mp.undo()
    return run


def test_no_loader_runs_a_crafted_checkpoint(smoke_run, tmp_path, monkeypatch):
    from hilmd.cli import build_cli, load_run
    from hilmd.model.projection import LinearProjection

    marker = tmp_path / "marker"
    run = tmp_path / "run"
    shutil.copytree(smoke_run, run)
    evil = _craft(run / "checkpoints" / "final.ckpt", marker)
    with pytest.raises(pickle.UnpicklingError, match="Weights only load failed"):
        load_run(run)   # diagnostics/* load runs through here
    monkeypatch.chdir(ROOT)
    for sub in ("test", "fit", "validate", "predict"):   # --ckpt_path, through the CLI and Lightning
        with pytest.raises(pickle.UnpicklingError):
            build_cli([sub, "--config", str(run / "config.yaml"), "--ckpt_path", str(evil),
                       f"--run_dir={tmp_path / sub}", "--wandb.mode=disabled"])
    with pytest.raises(pickle.UnpicklingError):   # a pretrained projection given as a .pth file
        LinearProjection(8, 8, 4).load_pretrained(_craft(tmp_path / "proj.pth", marker))
    assert not marker.exists()


def test_lightning_reads_checkpoints_weights_only_by_default(smoke_run, tmp_path, monkeypatch, capsys):
    """The subcommands' ``weights_only`` defaults to true (Lightning's default leaves it to torch)."""
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    with pytest.raises(SystemExit):
        build_cli(["test", "--config", str(smoke_run / "config.yaml"), "--print_config"])
    assert "\nweights_only: true\n" in capsys.readouterr().out


# -- paths inside their root ------------------------------------------------------------------------
SYN = {"clips": 12, "seed": 2, "width": 96, "height": 64, "frames": 6, "invalid_fraction": 0.0}


pristine, root = raw_fixtures(SYN, "paths")


def test_annotation_image_id_cannot_leave_the_root(root, tmp_path):
    val = root / "rolisp" / "val.json"
    data = json.loads(val.read_text())
    first = data["annotations"][0]
    # a real clip outside the root, reachable through ../ from combined/
    outside = tmp_path / "outside" / "x"
    shutil.copytree((root / "combined" / first["image_id"].lstrip("/")).parent, outside)
    frame = next(outside.glob("frame_*.png")).name
    first["image_id"] = f"/../../outside/x/{frame}"
    val.write_text(json.dumps(data))
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2, shuffle=False)
    with pytest.raises(RolispFormatError, match=rf"val.json: annotation id {first['id']!r}: image_id "
                                                rf"'../../outside/x/{frame}' leaves .*combined"):
        dm.setup("validate")
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2, shuffle=False,
                               on_bad_sample="skip")
    dm.text_processor = tiny_text_processor(2)
    dm.setup("validate")
    assert dm.skip_counts()["val"] == {"path_outside_root": 1}
    ids = [i for b in dm.val_dataloader() for i in b["id"]]
    assert first["id"] not in ids and len(ids) == len(data["annotations"]) - 1


def test_drama_builder_refuses_a_url_leaving_combined(root, tmp_path):
    p = root / "integrated_output_v2.json"
    recs = json.loads(p.read_text())
    rel = recs[1]["s3_fileUrl"].split("combined/", 1)[1]
    outside = tmp_path / "elsewhere" / rel
    outside.parent.mkdir(parents=True)
    shutil.copy(root / "combined" / rel, outside)
    recs[1]["s3_fileUrl"] = f"s3://bucket/combined/../../elsewhere/{rel}"
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=r"record #1 \(s3://bucket/combined/\.\./\.\./elsewhere/.*leaves"):
        build_rolisp(root, tmp_path / "out", progress=False, log=None)


def test_shikra_and_trajectory_paths_stay_inside(tmp_path):
    data = tmp_path / "rd" / "rd.jsonl"
    ShikraRDDataModule(str(data), synthetic={"samples": 10, "seed": 0}).prepare_data()
    lines = data.read_text().splitlines()
    rec = json.loads(lines[0])
    shutil.copy(data.parent / rec["img_path"], tmp_path / "secret.png")
    rec["img_path"] = "../secret.png"
    data.write_text("\n".join([json.dumps(rec), *lines[1:]]) + "\n")
    with pytest.raises(RolispFormatError, match=r"rd.jsonl: line 1: img_path '\.\./secret.png' leaves"):
        ShikraRDDataModule(str(data), video_size=16, hr_size=32).setup("fit")

    import cv2
    import numpy as np

    traj = tmp_path / "traj"
    traj.mkdir()
    for k in range(5):
        cv2.imwrite(str(traj / f"f{k}.png"), np.full((20, 30, 3), 40 * k, np.uint8))
    wps = [[0, k + 1.0] for k in range(6)]
    good = {"id": "a", "frames": [f"f{k}.png" for k in range(5)], "waypoints": wps}
    for bad_frames in (["f0.png", "../f1.png"], ["f0.png", str(traj / "f1.png")]):   # ../ and absolute
        bad = {"id": "b", "frames": bad_frames, "waypoints": wps}
        for split in ("train", "val", "test"):
            (traj / f"{split}.json").write_text(json.dumps({"samples": [good, bad]}))
        with pytest.raises(RolispFormatError, match=r"sample #1 \(id 'b'\): frame .* (leaves|is absolute)"):
            TrajectoryQADataModule(traj_dir=str(traj), video_size=8, hr_size=16).setup("fit")


# -- the judge's key --------------------------------------------------------------------------------
KEY = "sk-test-SECRET-redirect"


class _Recorder(BaseHTTPRequestHandler):
    """The other host: records every request it gets (and would answer a score)."""

    def log_message(self, *a):
        pass

    def _any(self):
        self.server.seen.append((self.command, self.path, self.headers.get("Authorization")))
        out = json.dumps({"choices": [{"message": {"content": "5"}}]}).encode()
        self.send_response(200)
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)

    do_GET = do_POST = _any


class _Redirector(BaseHTTPRequestHandler):
    def log_message(self, *a):
        pass

    def do_POST(self):
        self.rfile.read(int(self.headers["Content-Length"]))
        self.send_response(self.server.code)
        self.send_header("Location", self.server.target)
        self.send_header("Content-Length", "0")
        self.end_headers()


@pytest.fixture
def two_hosts():
    servers = [ThreadingHTTPServer(("127.0.0.1", 0), h) for h in (_Redirector, _Recorder)]
    threads = [threading.Thread(target=s.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True) for s in servers]
    for t in threads:
        t.start()
    redirector, other = servers
    other.seen = []
    redirector.target = f"http://127.0.0.1:{other.server_address[1]}/v1/chat/completions"
    yield redirector, other
    for s, t in zip(servers, threads):
        s.shutdown()
        s.server_close()
        t.join(timeout=5)


@pytest.mark.parametrize("code", [301, 302, 303, 307, 308])
def test_judge_follows_no_redirect_to_another_host(two_hosts, tmp_path, code):
    from hilmd.evaluation.judge import JudgeConfig, JudgeError, judge_scores

    redirector, other = two_hosts
    redirector.code = code
    cfg = JudgeConfig(url=f"http://127.0.0.1:{redirector.server_address[1]}/v1", key=KEY, model="m",
                      cache_dir=str(tmp_path / "cache"), backoff=0.01, max_retries=1, timeout=5, workers=1)
    with pytest.raises(JudgeError, match=rf"HTTP {code} \(a redirect to 'http://127.0.0.1:{other.server_address[1]}/"):
        judge_scores(["a car"], ["a car"], cfg)
    assert other.seen == []   # the other host got nothing: no request, no key
