"""A preference dataset from a stranger stays data (issue 32): each attack below is crafted from a real tiny run's
exported dataset, rewritten as an attacker would (dataset.json then vouches for the new files: sizes and SHA-256
recomputed), and each is refused in one line, exit 2, with nothing written, before anything is imported, inflated
or trained on. The commands run forked from the warm server (forked_cli.py), except where peak memory is measured:
there `python -m drq_pref.cli.reward` runs as a plain process, so that its peak is its own, not the preloaded
torch of the server it would fork from. Variants of one attack are checked through `load_dataset`, in-process (a
command each would cost a second apiece)."""
import io
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import forked_cli
import numpy as np
import pytest
from cli_helpers import one_line_error, run
from tiny_runs import TINY

from drq_pref.run.compose import CONFIG_DIR
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.dataset import MAX_DEFLATION, load_dataset, sha256

BIN = Path(sys.executable).parent
# one session of 8 oracle labels at frame 1000
RUN = [*TINY, "method=pebble", "num_eval_episodes=0", "num_train_frames=1008", "feedback.queries_per_session=8",
       "feedback.first_session.updates=0"]
GIB = 1 << 30
BLOCK = 1 << 22
# a module that, if imported, leaves a mark
EVIL = "from pathlib import Path\nPath(__file__).with_name('imported').write_text('evilmod ran')\n"
MEMORY_MARGIN = 200 << 20  # refusing a 1 GiB bomb may cost at most this over refusing a small bad dataset


@pytest.fixture(scope="module")
def source(tmp_path_factory, train_cmd):
    """A real tiny run and its exported dataset: 8 pairs of 10-step windows, 32-pixel frames, re-renderable."""
    root = tmp_path_factory.mktemp("safety")
    out = run(train_cmd, *RUN, f"run_dir={root / 'run'}")
    assert out.returncode == 0, out.stderr[-3000:]
    out = forked_cli.run([str(BIN / "drq-pref-label"), str(root / "run"), "--export-dataset", str(root / "dataset")],
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return root / "dataset"


# ------------------------------------------------------------------------------------------------ crafting
def crafted(source, tmp_path, name="ds"):
    copy = tmp_path / name
    shutil.copytree(source, copy)
    return copy


def meta_of(ds):
    return json.loads((ds / "dataset.json").read_text())


def reseal(ds, meta=None):
    """dataset.json (or `meta`) made to vouch for the files as they now are: what an attacker rewrites too."""
    meta = meta_of(ds) if meta is None else meta
    for name, entry in meta["files"].items() if isinstance(meta.get("files"), dict) else ():
        file = ds / str(name)
        if isinstance(entry, dict) and file.is_file() and not file.is_symlink():
            entry.update(bytes=file.stat().st_size, sha256=sha256(file))
    (ds / "dataset.json").write_text(json.dumps(meta))
    return ds


def edited(ds, *edits, **keys):
    """The dataset with `keys` of dataset.json replaced, and each (path, value) of `edits`, a path a tuple of keys
    into it (("files", "frames.npz", "shape"), ...)."""
    meta = meta_of(reseal(ds))
    for path, value in (*edits, *(((k,), v) for k, v in keys.items())):
        node = meta
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
    (ds / "dataset.json").write_text(json.dumps(meta))
    return ds


def save_array(ds, name, array):
    np.save(ds / f"{name}.npy", array)
    meta = meta_of(ds)
    meta["files"][f"{name}.npy"].update(shape=list(array.shape))
    reseal(ds, meta)


def npy_header(shape, dtype="uint8"):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def deflated_zeros(head, zeros):
    """A raw deflate stream of `head` and then `zeros` zero bytes (a multiple of 4 MiB), built in milliseconds: after
    a full flush the deflater keeps no history, so every 4 MiB of zeros deflates to the same few kB."""
    deflater = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = deflater.compress(head) + deflater.flush(zlib.Z_FULL_FLUSH)
    block = deflater.compress(bytes(BLOCK)) + deflater.flush(zlib.Z_FULL_FLUSH)
    return first + block * (zeros // BLOCK) + deflater.flush()


def zip_of(name, stream, local_size, central_size, crc=0xDEADBEEF, packed=None):
    """A zip archive of one deflated member, written field by field (APPNOTE.TXT 4.3.7, 4.3.12, 4.3.16) so that its
    sizes can lie: the local header says `local_size`, the central directory `central_size`, and both the deflated
    size `packed` (the stream's own length unless given)."""
    name, packed = name.encode(), len(stream) if packed is None else packed
    local = struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, 8, 0, 33, crc, packed, local_size, len(name), 0)
    central = struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, 8, 0, 33, crc, packed, central_size,
                          len(name), 0, 0, 0, 0, 0, 0)
    start = len(local) + len(name) + len(stream)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, 1, 1, len(central) + len(name), start, 0)
    return local + name + stream + central + name + end


def zeros_crc(head, zeros):
    """The CRC-32 of `head` and then `zeros` zero bytes (a multiple of 4 MiB): what a truthful archive records."""
    crc, block = zlib.crc32(head), bytes(BLOCK)
    for _ in range(zeros // BLOCK):
        crc = zlib.crc32(block, crc)
    return crc


def truthful_bomb(ds, size):
    """`ds` made to describe frames of `size` pixels a side, consistently (image_size, the frames' shape), and its
    frames.npz a valid archive of that many zero bytes (true sizes, true CRC): deflated some 1000x."""
    meta = meta_of(ds)
    meta["image_size"] = size
    shape = [*meta["files"]["frames.npz"]["shape"][:4], size, size]
    meta["files"]["frames.npz"]["shape"] = shape
    head, zeros = npy_header(shape), int(np.prod(shape))
    (ds / "frames.npz").write_bytes(zip_of("frames.npy", deflated_zeros(head, zeros), len(head) + zeros,
                                           len(head) + zeros, crc=zeros_crc(head, zeros)))
    return reseal(ds, meta), len(head) + zeros


def frames_entry(ds):
    entry = meta_of(ds)["files"]["frames.npz"]
    shape = tuple(entry["shape"])
    return shape, int(np.prod(shape))


def listing(root):
    return sorted((str(p.relative_to(root)), p.lstat().st_size, p.lstat().st_mtime_ns) for p in root.rglob("*"))


# ------------------------------------------------------------------------------------------------ refusing
def reward_cmd(*args, cwd, env=None):
    return forked_cli.run([str(BIN / "drq-pref-reward"), *map(str, args)], timeout=300, cwd=cwd, env=env)


def command_refuses(ds, pattern, *extra, env=None):
    """drq-pref-reward on `ds`: one line matching `pattern`, exit 2, and nothing written in the folder around the
    dataset, where the command runs."""
    before = listing(ds.parent)
    one_line_error(reward_cmd(ds, *extra, cwd=ds.parent, env=env), pattern)
    assert listing(ds.parent) == before


def refused(ds, pattern):
    before = listing(ds.parent)
    with pytest.raises(DrqPrefError, match=pattern) as caught:
        load_dataset(ds)
    assert "\n" not in str(caught.value)
    assert listing(ds.parent) == before


# runs a command and writes its peak RSS (kB) to argv[1]: RUSAGE_CHILDREN of a process whose only child it is
MEASURED = ("import resource, subprocess, sys; code = subprocess.call(sys.argv[2:]); "
            "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)); "
            "sys.exit(code)")


def plain_refusal(ds):
    """`python -m drq_pref.cli.reward DS` as a plain process, and its peak resident memory in bytes. Not forked
    from the warm server (whose torch a fork's peak would include), and not started by this test process either:
    Linux carries the resident size of the process that forks into the peak of the program it then runs, so a
    command started from pytest (some 240 MB with torch) would peak at no less. A small Python between them starts
    it and reads the peak as RUSAGE_CHILDREN, of which this command is its only child."""
    rss = ds.parent / f".{ds.name}.rss"
    done = subprocess.run([sys.executable, "-c", MEASURED, str(rss), sys.executable, "-m", "drq_pref.cli.reward",
                           str(ds)], capture_output=True, text=True, cwd=ds.parent, timeout=120)
    peak = int(rss.read_text()) * 1024  # Linux gives kB
    rss.unlink()
    return done, peak


@pytest.fixture(scope="module")
def baseline_rss(source, tmp_path_factory):
    """The peak of the same command refusing a small, harmless bad dataset (a NaN target): the process's own."""
    ds = crafted(source, tmp_path_factory.mktemp("baseline"))
    target = np.load(ds / "target.npy")
    target[0] = np.nan
    save_array(ds, "target", target)
    done, peak = plain_refusal(ds)
    one_line_error(done, r"target must be finite, in \[0, 1\]")
    return peak


def assert_bounded(ds, baseline, pattern):
    before = listing(ds.parent)
    done, peak = plain_refusal(ds)
    one_line_error(done, pattern)
    assert listing(ds.parent) == before
    print(f"\npeak RSS refusing {ds.name}: {peak / 2**20:.0f} MiB; refusing a small bad dataset: "
          f"{baseline / 2**20:.0f} MiB")
    assert peak - baseline < MEMORY_MARGIN, (peak, baseline)


# ------------------------------------------------------------------------------------------------ names
def test_a_task_that_is_a_path_is_refused_before_hydra_could_read_a_file(source, tmp_path):
    ds = crafted(source, tmp_path)
    (ds / "evil.yaml").write_text("# @package _global_\nreward:\n  lr: 1000.0\n")  # shipped inside the dataset
    path_task = os.path.relpath(ds / "evil", CONFIG_DIR / "task")  # ../../../.../ds/evil: Hydra finds evil.yaml
    edited(ds, task=path_task)
    command_refuses(ds, r"names task '\.\./\.\./.*, which is not a task's name .*: refused")
    for task in (str(ds / "evil"), "cartpole_balance,walker_walk", "", 7, "dmc/../dmc", "cartpole balance"):
        refused(edited(ds, task=task), r"names task .*which is not a task's name|names no task")


def test_a_task_that_imports_a_module_runs_nothing_unless_the_command_names_it(source, tmp_path):
    code = tmp_path / "code"
    code.mkdir()
    (code / "evilmod.py").write_text(EVIL)
    env = {**os.environ, "PYTHONPATH": str(code)}
    ds = edited(crafted(source, tmp_path), task="evilmod:make")
    command_refuses(ds, r"names task 'evilmod:make', which would import module 'evilmod' .*nothing was imported.* "
                        r"--task <task>", env=env)
    edited(ds, task="gym:evilmod:X")
    command_refuses(ds, r"names task 'gym:evilmod:X', which would import module 'evilmod'", env=env)
    command_refuses(ds, r"is of task 'gym:evilmod:X', not 'cartpole_balance' \(--task\)", "--task",
                    "cartpole_balance", env=env)
    assert not (code / "imported").exists()
    # named by the command itself, it is the user's choice, and runs (here it then registers no Gymnasium env)
    out = reward_cmd(ds, "--task", "gym:evilmod:X", "--epochs", "1", cwd=tmp_path, env=env)
    assert (code / "imported").exists(), out.stderr
    one_line_error(out, r"unknown Gymnasium env in task 'gym:evilmod:X'")


def test_training_on_a_dataset_never_builds_a_task_the_dataset_names(source, tmp_path, train_cmd):
    """reward.pretrain_from compares the dataset's task with the run's (which the user typed) before reading any
    array: a dataset of another task, even one that would import a module, is one line and imports nothing."""
    code = tmp_path / "code"
    code.mkdir()
    (code / "evilmod.py").write_text(EVIL)
    ds = edited(crafted(source, tmp_path), task="gym:evilmod:X")
    out = run(train_cmd, *RUN, f"reward.pretrain_from={ds}", f"run_dir={tmp_path / 'run'}",
              env={**os.environ, "PYTHONPATH": str(code)})
    one_line_error(out, r"does not fit this run: task 'gym:evilmod:X' \(the run's: 'cartpole_balance'\)")
    assert not (code / "imported").exists() and not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------------------------ bombs
def test_a_zip_bomb_is_refused_uninflated_in_bounded_memory(source, tmp_path, baseline_rss):
    """frames.npz whose one member inflates to 1 GiB (1 MB on disk): its declared size is refused from the central
    directory, before anything inflates."""
    ds = crafted(source, tmp_path, "bomb")
    head = npy_header((GIB,))
    size = len(head) + GIB
    (ds / "frames.npz").write_bytes(zip_of("frames.npy", deflated_zeros(head, GIB), size, size))
    reseal(ds)
    assert (ds / "frames.npz").stat().st_size < 2 << 20
    shape, expected = frames_entry(ds)
    assert_bounded(ds, baseline_rss, rf"frames.npy inflates to {size:,} bytes; uint8 {re.escape(str(list(shape)))} "
                                     rf"takes {expected:,} and a header: refused uninflated")


def test_a_member_that_inflates_past_its_declared_size_is_read_to_that_size_only(source, tmp_path, baseline_rss):
    """The same bomb with its central directory lying: it declares the member as large as the frames should be (the
    local header still says 1 GiB). The header and the frames' bytes are inflated, no more; the CRC then differs."""
    ds = crafted(source, tmp_path, "liar")
    shape, expected = frames_entry(ds)
    head = npy_header(shape)
    (ds / "frames.npz").write_bytes(zip_of("frames.npy", deflated_zeros(head, GIB), len(head) + GIB,
                                           len(head) + expected))
    reseal(ds)
    assert_bounded(ds, baseline_rss, r"frames.npz: frames.npy is unreadable past its header \(BadZipFile: Bad CRC-32")
    # the stream ends before its declared size (half of it, of frames that barely deflate): one line too
    noise = np.random.default_rng(0).integers(0, 256, expected, np.uint8).tobytes()
    deflater = zlib.compressobj(9, zlib.DEFLATED, -15)
    stream = deflater.compress(head + noise) + deflater.flush()
    (ds / "frames.npz").write_bytes(zip_of("frames.npy", stream[:len(stream) // 2], len(head) + expected,
                                           len(head) + expected))
    refused(reseal(ds), r"frames.npy (ends after|is unreadable past its header)")


def test_a_truthful_bomb_with_a_nan_target_is_refused_before_its_frames_inflate(source, tmp_path, baseline_rss):
    """The red team's dataset: every number agrees (image_size, the frames' shape, the archive's sizes, CRC and
    SHA-256), the frames inflate some 1000x, and one target is NaN. It made drq-pref-reward peak at 2 GB for 11 s
    before refusing the NaN: every other array and labels.json are now read and checked first. Its own 3000 pixels a
    side are refused from dataset.json; at the 1024 allowed, 624 MiB of frames are never inflated."""
    ds = crafted(source, tmp_path, "red_team")
    target = np.load(ds / "target.npy")
    target[0] = np.nan
    save_array(ds, "target", target)
    meta = meta_of(ds)
    meta["image_size"] = 3000
    meta["files"]["frames.npz"]["shape"][4:] = [3000, 3000]
    refused(reseal(ds, meta), r"dataset.json: image_size must be an integer from 1 to 1024, got 3000$")
    ds, inflated = truthful_bomb(ds, 1024)
    assert inflated > 600 << 20 and (ds / "frames.npz").stat().st_size < 1 << 20
    with zipfile.ZipFile(ds / "frames.npz") as archive:  # a valid archive: its one member's sizes are true
        assert archive.getinfo("frames.npy").file_size == inflated
    assert_bounded(ds, baseline_rss, r"target.npy holds nan in pair 0 \(1 pairs in all\): target must be finite")


def test_a_truthful_bomb_is_refused_by_its_deflation_ratio_uninflated(source, tmp_path, baseline_rss):
    """The same dataset with its targets sound: its frames, 624 MiB out of 640 kB, deflate past what rendered frames
    do (the tests' own export some 30x, below a quarter of the bound), and are refused from the central directory.
    A directory that overstates the deflated bytes, to feign a ratio, gains nothing: the archive's size bounds them."""
    with zipfile.ZipFile(source / "frames.npz") as archive:
        real = archive.getinfo("frames.npy")
    assert real.file_size / real.compress_size < MAX_DEFLATION / 4, (real.file_size, real.compress_size)
    ds, inflated = truthful_bomb(crafted(source, tmp_path, "ratio"), 1024)
    assert_bounded(ds, baseline_rss, rf"frames.npz: 'frames.npy' inflates to {inflated:,} bytes from [\d,]+ "
                                     rf"\(1,0\d\dx; .*a dataset's may at most {MAX_DEFLATION}x\): refused uninflated")
    head = npy_header(frames_entry(ds)[0])
    stream = deflated_zeros(head, inflated - len(head))
    (ds / "frames.npz").write_bytes(zip_of("frames.npy", stream, inflated, inflated, packed=100 * len(stream)))
    refused(reseal(ds), rf"inflates to {inflated:,} bytes from {(ds / 'frames.npz').stat().st_size:,} \(1,0\d\dx; ")


def test_a_members_npy_header_is_checked_before_its_array_is_inflated(source, tmp_path):
    ds = crafted(source, tmp_path)
    shape, expected = frames_entry(ds)
    noise = np.random.default_rng(0).integers(0, 256, expected, np.uint8).tobytes()  # deflates as little as frames
    for claim in ((1 << 42,), (shape[0] * 2, *shape[1:-1], shape[-1] // 2)):  # 4 TiB; the same bytes, another shape
        head = npy_header(claim)
        with zipfile.ZipFile(ds / "frames.npz", "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("frames.npy", head + noise)
        reseal(ds)
        command_refuses(ds, rf"frames.npy holds uint8 \[{claim[0]}.*\], expected uint8 "
                            rf"{re.escape(str(list(shape)))}: refused unread")


def test_an_archive_holding_more_than_its_one_member_is_refused(source, tmp_path):
    ds = crafted(source, tmp_path)
    with zipfile.ZipFile(ds / "frames.npz", "a") as archive:
        archive.writestr("evil.npy", b"x")
    reseal(ds)
    command_refuses(ds, r"holds 'frames.npy', 'evil.npy', expected the one member 'frames.npy': refused unread")
    shape, expected = frames_entry(ds)
    with zipfile.ZipFile(ds / "frames.npz", "w", zipfile.ZIP_BZIP2) as archive:
        archive.writestr("frames.npy", npy_header(shape) + bytes(expected))
    refused(reseal(ds), r"compressed by method 12 .*refused unread")
    (ds / "frames.npz").write_bytes(b"PK\x05\x06" + bytes(18))  # an empty archive
    refused(reseal(ds), r"holds nothing, expected the one member")


def test_every_npy_header_and_size_is_checked_against_the_description(source, tmp_path):
    ds = crafted(source, tmp_path)
    actions = np.load(ds / "actions.npy")
    np.save(ds / "actions.npy", np.zeros((*actions.shape[:-1], 2), np.float32))  # a header dataset.json does not say
    reseal(ds)
    command_refuses(ds, r"actions.npy holds float32 \[8, 2, 10, 2\], expected float32 \[8, 2, 10, 1\]: refused unread")
    for name, array in (("actions", actions.astype(">f4")), ("actions", np.asfortranarray(np.zeros((8, 2, 10, 3),
                                                                                                     np.float32))),
                        ("target", np.array([{"p": 1}] * 8, dtype=object))):  # a pickled object array
        ds = crafted(source, tmp_path, f"{name}_{array.dtype.str}_{array.flags.f_contiguous}")
        np.save(ds / f"{name}.npy", array, allow_pickle=True)
        refused(reseal(ds), rf"{name}.npy holds .*expected float32 .*refused unread")
    ds = crafted(source, tmp_path, "claims_4_tib")  # a header claiming 4 TiB, the file a few bytes
    (ds / "rewards.npy").write_bytes(npy_header((1 << 40,), "float32"))
    refused(reseal(ds), r"rewards.npy holds float32 \[1099511627776\], expected")
    ds = crafted(source, tmp_path, "trailing")
    (ds / "target.npy").write_bytes((ds / "target.npy").read_bytes() + bytes(4096))
    refused(reseal(ds), r"target.npy holds 4,128 bytes after its header; float32 \[8\] is 32: refused unread")


def test_declared_shapes_must_follow_from_the_counts_and_settings(source, tmp_path):
    ds = crafted(source, tmp_path)
    command_refuses(edited(ds, (("counts", "pairs"), 9)), r"frames should be \[9, 2, 13, 3, 32, 32\] for 9 pairs of "
                                                        r"10-step windows, got \[8, 2, 13, 3, 32, 32\]")
    meta = meta_of(crafted(source, tmp_path, "large"))
    meta["files"]["frames.npz"]["shape"] = [8, 2, 13, 3, 32, 320]  # ten times the frames the settings make
    refused(reseal(tmp_path / "large", meta), r"frames should be \[8, 2, 13, 3, 32, 32\]")
    refused(edited(crafted(source, tmp_path, "window"), window=11), r"window 11 is not segment \+ 2 x time_shift")
    refused(edited(crafted(source, tmp_path, "rerenders"), rerenders=False), r"rerenders is False, but physics")


def test_a_dataset_larger_than_this_machine_is_refused_unread(source, tmp_path):
    """A description whose counts and shapes agree, of a billion pairs: nothing is opened."""
    ds = crafted(source, tmp_path)
    meta = meta_of(ds)
    n = 10**9
    for entry in meta["files"].values():
        if "shape" in entry:
            entry["shape"][0] = n
    meta["counts"]["pairs"] = n
    refused(reseal(ds, meta), r"declares [\d,.]+ GiB of arrays, more than this machine's [\d,.]+ GiB of "
                                     r"memory: refused unread")


@pytest.mark.parametrize("path, value, pattern", [
    (("counts", "pairs"), "eight", r"counts.pairs must be an integer >= 0, got 'eight'"),
    (("counts", "pairs"), "x" * 100_000, r"counts.pairs must be an integer >= 0, got 'x{79}\.\.\.$"),
    (("counts", "labels"), True, r"counts.labels must be an integer >= 0, got True"),
    (("segment",), 10.0, r"segment must be an integer >= 1, got 10.0"),
    (("frame_stack",), -3, r"frame_stack must be an integer from 1 to 64, got -3"),
    (("frame_stack",), 65, r"frame_stack must be an integer from 1 to 64, got 65"),
    (("image_size",), 1025, r"image_size must be an integer from 1 to 1024, got 1025"),
    (("version",), True, r"of version True; this drq_pref reads version 1"),
    (("files", "frames.npz", "shape"), 8, r"frames.npz's shape must be a list of integers >= 0, got 8"),
    (("files", "frames.npz", "shape"), [8, 2, "13", 3, 32, 32], r"shape must be a list of integers >= 0"),
    (("files", "actions.npy", "bytes"), "896", r"actions.npy's bytes must be an integer >= 0, got '896'"),
    (("files", "actions.npy", "sha256"), 0, r"actions.npy's sha256 must be 64 hex digits"),
    (("files", "actions.npy", "dtype"), "float64", r"says actions.npy holds 'float64'; version 1 stores actions as "
                                                   r"float32"),
    (("files",), [], r"files must map each file's name to its description"),
    (("counts",), 8, r"counts must hold pairs and labels"),
    (("render_quality",), ["fast"], r"render_quality must be a name"),
])
def test_words_for_numbers_and_numbers_for_lists_are_one_line(source, tmp_path, path, value, pattern):
    refused(edited(crafted(source, tmp_path), (path, value)), pattern)


def test_the_command_refuses_a_word_for_a_count_in_one_line(source, tmp_path):
    command_refuses(edited(crafted(source, tmp_path), (("counts", "pairs"), "eight")),
                    r"counts.pairs must be an integer >= 0, got 'eight'")


# ------------------------------------------------------------------------------------------------ files
def test_only_the_formats_own_file_names_are_read(source, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(source, elsewhere)  # a whole second dataset beside it: a path would read its files
    ds = crafted(source, tmp_path)
    meta = meta_of(ds)
    meta["files"]["../elsewhere/frames.npz"] = meta["files"].pop("frames.npz")
    reseal(ds, meta)
    command_refuses(ds, r"lists '\.\./elsewhere/frames.npz', which is none of a version 1 dataset's files .*refused")
    for name in (str(elsewhere / "frames.npz"), "frames.npy", "frames.npz/", "evil.npy"):
        ds = crafted(source, tmp_path, f"named_{len(name)}")
        meta = meta_of(ds)
        meta["files"][name] = dict(meta["files"]["frames.npz"])
        if name != "frames.npy":  # frames.npz and frames.npy both listed: not "the later wins"
            del meta["files"]["frames.npz"]
        shutil.copy(ds / "frames.npz", ds / "frames.npy")
        refused(reseal(ds, meta), rf"lists '{re.escape(name)}', which is none of a version 1 dataset's files")


def test_a_symlink_fifo_or_device_among_the_files_is_refused_unfollowed(source, tmp_path):
    ds = crafted(source, tmp_path)
    shutil.copytree(source, tmp_path / "elsewhere")
    (ds / "frames.npz").unlink()
    (ds / "frames.npz").symlink_to(tmp_path / "elsewhere" / "frames.npz")  # its size and SHA-256 as listed
    command_refuses(ds, r"frames.npz is a symbolic link: refused, not followed")
    ds = crafted(source, tmp_path, "zero")
    (ds / "dataset.json").unlink()
    (ds / "dataset.json").symlink_to("/dev/zero")
    refused(ds, r"dataset.json is a symbolic link")
    ds = crafted(source, tmp_path, "fifo")
    (ds / "labels.json").unlink()
    os.mkfifo(ds / "labels.json")
    refused(ds, r"labels.json is not a regular file \(a folder, FIFO or device\): refused unread")
    ds = crafted(source, tmp_path, "folder")
    (ds / "actions.npy").unlink()
    (ds / "actions.npy").mkdir()
    refused(ds, r"actions.npy is not a regular file")


# ------------------------------------------------------------------------------------------------ JSON
def test_json_is_capped_in_depth_and_bytes_with_keys_unique(source, tmp_path):
    ds = crafted(source, tmp_path)
    text = (ds / "dataset.json").read_text()
    # a second "task" key after the first: json would keep the last (walker settings for a cartpole dataset)
    (ds / "dataset.json").write_text(text.replace('"task": "cartpole_balance",',
                                                  '"task": "cartpole_balance", "task": "walker_walk",'))
    command_refuses(ds, r"dataset.json: the key 'task' appears twice in one object")
    meta = meta_of(source)
    meta["source"]["run_dir"] = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["deep"]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]
    (ds / "dataset.json").write_text(json.dumps(meta))
    refused(ds, r"dataset.json nests \d\d levels deep, more than the 32 such a file may: refused")
    (ds / "dataset.json").write_text("[" * 200_000 + "]" * 200_000)  # a RecursionError for Python's parser
    refused(ds, r"dataset.json nests 200000 levels deep")
    (ds / "dataset.json").write_text(json.dumps(meta_of(source)).replace('"segment": 10', '"segment": NaN'))
    refused(ds, r"dataset.json: NaN is not a number JSON allows")
    (ds / "dataset.json").write_bytes(b'{"format": "\xff"}')
    refused(ds, r"dataset.json is not JSON \(UnicodeDecodeError")
    (ds / "dataset.json").write_text(json.dumps(meta_of(source)) + " " * (1 << 20))
    refused(ds, r"dataset.json is larger than the 1,048,576 bytes such a file may have: refused unread")


def test_labels_json_is_capped_by_its_declared_labels(source, tmp_path):
    ds = crafted(source, tmp_path)
    labels = json.loads((ds / "labels.json").read_text())
    labels["annotator"][0] = "x" * 40_000  # 8 labels take a few kB at most
    (ds / "labels.json").write_text(json.dumps(labels))
    reseal(ds)
    command_refuses(ds, r"labels.json has 40,\d+ bytes, more than 8 labels take \(at most 33,792\): refused unread")
    for edit, pattern in (({"pair": [[[0]]] * 8}, r"labels.json nests 4 levels deep, more than the 2"),
                          ({"pair": [0] * 9}, r"has columns of 8, 9 labels; dataset.json counts 8"),
                          ({"pair": [True] * 8}, r"labels of pairs the dataset does not hold"),
                          ({"annotator": [""] * 8}, r"an annotator that is no name of 1 to 200 characters"),
                          ({"choice": ["maybe"] * 8}, r"a choice that is none of left, right, equal, skip"),
                          ({"time": [-5] * 8}, r"a time that is neither null nor Unix seconds"),
                          ({"evil": []}, r"is no label table")):
        (ds / "labels.json").write_text(json.dumps({**labels, "annotator": ["oracle"] * 8, **edit}))
        refused(reseal(ds), pattern)


# ------------------------------------------------------------------------------------------------ values
def test_nan_targets_are_refused_before_training(source, tmp_path):
    """They made drq-pref-reward exit 0 with a held-out accuracy of 1.0."""
    ds = crafted(source, tmp_path)
    target = np.load(ds / "target.npy")
    target[3] = np.nan
    save_array(ds, "target", target)
    command_refuses(ds, r"target.npy holds nan in pair 3 \(1 pairs in all\): target must be finite, in \[0, 1\]")


def test_training_on_a_dataset_refuses_nan_targets_before_the_run_starts(source, tmp_path, train_cmd):
    """They made reward.pretrain_from warn twice and end in dm_control's PhysicsError, leaving a checkpoint."""
    ds = crafted(source, tmp_path)
    target = np.load(ds / "target.npy")
    target[:] = np.nan
    save_array(ds, "target", target)
    out = run(train_cmd, *RUN, f"reward.pretrain_from={ds}", f"run_dir={tmp_path / 'run'}")
    one_line_error(out, r"target.npy holds nan in pair 0 \(8 pairs in all\)")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name, index, value, pattern", [
    ("target", 2, 50.0, r"target.npy holds 50.0 in pair 2 .*: target must be finite, in \[0, 1\]"),
    ("target", 0, -0.5, r"target must be finite, in \[0, 1\]"),
    ("target", 1, np.inf, r"target.npy holds inf in pair 1"),
    ("actions", (5, 1, 3, 0), np.inf, r"actions.npy holds inf in pair 5 .*actions must be finite, in \[-1, 1\]"),
    ("actions", (0, 0, 0, 0), 2.0, r"actions.npy holds 2.0 in pair 0"),
    ("actions", (7, 0, 9, 0), np.nan, r"actions.npy holds nan in pair 7"),
    ("rewards", (1, 1, 1), np.nan, r"rewards.npy holds nan in pair 1 .*rewards must be finite"),
    ("true_rewards", (4, 0, 2), -np.inf, r"true_rewards.npy holds -inf in pair 4 .*true_rewards must be finite"),
    ("physics", (6, 1, 0, 0), np.nan, r"physics.npy holds nan in pair 6 .*physics must be finite"),
    ("scenes", (2, 0, 0), np.inf, r"scenes.npy holds inf in pair 2 .*scenes must be finite"),
    ("starts", (3, 1), -1, r"starts.npy holds -1 in pair 3 .*starts must be >= 0"),
    ("session", 0, -1, r"session must be >= 0"),
    ("frame", 7, -1000, r"frame.npy holds -1000 in pair 7"),
])
def test_values_out_of_their_range_are_refused(source, tmp_path, name, index, value, pattern):
    ds = crafted(source, tmp_path)
    array = np.load(ds / f"{name}.npy")
    array[index] = value
    save_array(ds, name, array)
    refused(ds, pattern)


# ------------------------------------------------------------------------------------------------ options
@pytest.mark.parametrize("option, pattern", [
    (["--lr", "nan"], r"argument --lr: reward.lr must be a positive number, got nan"),
    (["--lr", "-1"], r"argument --lr: reward.lr must be a positive number, got -1.0"),
    (["--holdout", "nan"], r"argument --holdout: takes a share in \(0, 1\), got 'nan'"),
    (["--stop-accuracy", "1.5"], r"argument --stop-accuracy: reward.stop_accuracy must be a number in \(0, 1\]"),
    (["--epochs", "0"], r"argument --epochs: reward.epochs must be a positive integer, got 0"),
    (["--seed", "-1"], r"argument --seed: takes an integer >= 0"),
])
def test_bad_numbers_on_the_command_line_are_one_line_before_the_dataset_is_read(source, tmp_path, option, pattern):
    """The dataset has NaN targets: were it read, the line would say so."""
    ds = crafted(source, tmp_path)
    target = np.load(ds / "target.npy")
    target[0] = np.nan
    save_array(ds, "target", target)
    command_refuses(ds, pattern, *option)
