import sys

from huskyloc.cli import main

sys.exit(main())
