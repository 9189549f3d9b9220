"""Files a user owns: the one atomic writer, the output-folder lock, and checks of files handed over."""

from a2j.fileio.archive import check_zip_crc, model_path
from a2j.fileio.atomic import atomic_write, umask, write_json_atomic, write_target
from a2j.fileio.lock import LOCK_FILE, FolderLocked, check_folder, file_above, is_lock_file, lock_folder

__all__ = ["atomic_write", "write_json_atomic", "write_target", "umask", "lock_folder", "FolderLocked",
           "is_lock_file", "LOCK_FILE", "check_folder", "file_above", "check_zip_crc", "model_path"]
