import shutil

import h5py
import pytest

from tsgrasp.data.dataset import DatasetConfig, GraspDataset
from tsgrasp.data.generate import shard_path
from tsgrasp.data.shards import list_examples, read_trajectory


def copy_set(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_truncated_or_foreign_shards_name_the_file(tmp_path, tiny_dataset):
    root = copy_set(tiny_dataset.out, tmp_path / "data")
    shard = shard_path(root, 1)
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"shard-00001.h5: expected a tsgrasp-shard file .*truncated file"):
        list_examples(shard, None)
    with pytest.raises(ValueError, match=r"shard-00001.h5: .*re-running `tsgrasp generate`"):
        GraspDataset(root, None, DatasetConfig(frames=2))
    shard.write_text("not hdf5 at all")
    with pytest.raises(ValueError, match=r"shard-00001.h5: .*file signature not found"):
        list_examples(shard, None)


def test_a_corrupt_chunk_names_the_shard_and_trajectory(tmp_path, tiny_dataset):
    root = copy_set(tiny_dataset.out, tmp_path / "data")
    shard = shard_path(root, 0)
    with h5py.File(shard) as f:
        offset = f["scene_000000/traj_0/depth"].id.get_chunk_info(0).byte_offset
    data = bytearray(shard.read_bytes())
    data[offset + 20 : offset + 200] = bytes(180)  # zero part of the first depth chunk's gzip stream
    shard.write_bytes(bytes(data))
    message = r"shard-00000.h5: cannot read scene_000000/traj_0"
    with h5py.File(shard, "r") as f, pytest.raises(ValueError, match=message):
        read_trajectory(f, "scene_000000", "traj_0", slice(0, 2))


def test_object_ids_outside_the_library_are_refused(tmp_path, tiny_dataset):
    """A shard's object ids become file names: ../../x must not be read when re-rendering."""
    root = copy_set(tiny_dataset.out, tmp_path / "data")
    with h5py.File(shard_path(root, 0), "r+") as f:
        ids = f["scene_000000/object_ids"]
        ids[0] = "../../../outside"
    ds = GraspDataset(root, None, DatasetConfig(frames=2, points_per_frame=500, fresh_trajectories=True),
                      render=tiny_dataset.render)
    with pytest.raises(ValueError, match="resolves outside"):
        ds[0]
    assert GraspDataset(root, None, DatasetConfig(frames=2, points_per_frame=500))[0]["points"].isfinite().all()


def test_a_data_set_path_that_is_missing_or_its_shards_folder_says_so(tmp_path):
    with pytest.raises(ValueError, match="no such directory"):
        GraspDataset(tmp_path / "nope", "test", DatasetConfig())
    (tmp_path / "shards").mkdir()
    with pytest.raises(ValueError, match="is a shards folder: pass its parent"):
        GraspDataset(tmp_path / "shards", "test", DatasetConfig())
