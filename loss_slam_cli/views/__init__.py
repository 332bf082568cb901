"""Views of a finished run folder, where robotics people look: rerun (.rrd), Foxglove (map.mcap), map.png.

    from loss_slam_cli.views import write_map_mcap, write_map_png, write_rrd
    write_rrd(Path("runs/em"), Path("runs/em/map.rrd"))   # needs the `rerun` extra
    write_map_mcap(Path("runs/em"))                       # RUN/map.mcap, needs the `foxglove` extra
    write_map_png(Path("runs/em"))                        # RUN/map.png

The extras are imported only when their writer runs.
"""

from loss_slam_cli.views.foxglove_mcap import write_map_mcap
from loss_slam_cli.views.map_png import write_map_png, write_map_pngs
from loss_slam_cli.views.rerun_log import write_rrd

__all__ = ["write_map_mcap", "write_map_png", "write_map_pngs", "write_rrd"]
