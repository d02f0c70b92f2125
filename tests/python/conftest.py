"""pytest setup: one torch thread (on a shared 2-core machine two threads were up to 10x slower
than one, measured with dslo_ref.bench), and dslo_ref importable from a plain checkout too."""
import os
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "python"))
DATA = os.path.join(ROOT, "tests", "data")

torch.set_num_threads(1)
