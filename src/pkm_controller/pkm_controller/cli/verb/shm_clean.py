"""`./pkm shm clean`: remove the shared-memory files that Fast DDS processes killed with SIGKILL
left in /dev/shm (as eProsima's `fastdds shm clean`, which the PyPI wheels do not ship)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller.cli.verb import Verb


class ShmCleanVerb(Verb):
    name = "shm clean"
    help = "remove Fast DDS shared-memory files of dead processes from /dev/shm (files in use are kept)"
    group_help = "Fast DDS shared memory"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--dry-run", action="store_true",
                            help="list what would be removed, remove nothing")
        parser.add_argument("--directory", default=None, help="shared-memory directory (default /dev/shm)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import fastdds_shm

        directory = Path(args.directory) if args.directory else fastdds_shm.SHM_DIRECTORY
        zombies = fastdds_shm.find_zombies(directory)
        if args.dry_run:
            for zombie in zombies:
                print(f"{zombie.kind}: {', '.join(path.name for path in zombie.files)}")
            print(f"would remove {fastdds_shm.summary(zombies)}")
            return 0
        removed, freed = fastdds_shm.remove_zombies(zombies)
        print(f"removed {fastdds_shm.summary(zombies)}: {removed} files, {freed / 1e6:.1f} MB freed")
        return 0
