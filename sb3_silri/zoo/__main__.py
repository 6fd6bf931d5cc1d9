"""``python -m sb3_silri.zoo``: the same as ``sb3-silri-zoo``."""

from sb3_silri.zoo.launcher import main

main()
