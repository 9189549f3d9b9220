"""Files a user owns: the one atomic writer and its family (bytes, text, JSON, PNG, .mat, .npz), the
output-folder lock, and checks of files handed over."""

from a2j.fileio.archive import check_zip_crc, model_path
from a2j.fileio.atomic import atomic_write, pid_alive, staged, umask, write_json_atomic, write_target
from a2j.fileio.lock import LOCK_FILE, FolderLocked, check_folder, file_above, is_lock_file, lock_folder
from a2j.fileio.writers import encode_png, write_bytes, write_json, write_mat, write_npz, write_png, write_text

__all__ = ["atomic_write", "staged", "pid_alive", "write_json_atomic", "write_target", "umask", "lock_folder",
           "FolderLocked", "is_lock_file", "LOCK_FILE", "check_folder", "file_above", "check_zip_crc", "model_path",
           "write_bytes", "write_text", "write_json", "encode_png", "write_png", "write_mat", "write_npz"]
