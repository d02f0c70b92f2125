"""pytest setup: two threads at most, and dslo_ref importable from a plain checkout too."""
import os
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools", "python"))
DATA = os.path.join(ROOT, "tests", "data")

torch.set_num_threads(2)
