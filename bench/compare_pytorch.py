#!/usr/bin/python3
"""omniloc vs PyTorch only: kept for old command lines; bench/compare.py (the three-peer comparison) does the
work with --peers pytorch,omniloc. Same arguments as compare.py (--omniloc, --archs, --threads, --runs, ...)."""
import os
import sys

here = os.path.dirname(os.path.abspath(__file__))
os.execv(sys.executable, [sys.executable, os.path.join(here, 'compare.py'), '--peers', 'pytorch,omniloc',
                          *sys.argv[1:]])
