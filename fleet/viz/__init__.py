"""Pictures: rerun recordings and matplotlib summary panels."""

from fleet.viz.rerun_log import import_rerun

import_rerun()  # before any module here imports rerun: its write_footer warning filtered
