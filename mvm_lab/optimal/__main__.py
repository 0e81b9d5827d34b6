"""python -m mvm_lab.optimal"""

import sys

from .cli import main

sys.exit(main())
