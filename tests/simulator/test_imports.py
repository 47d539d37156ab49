import subprocess
import sys


def test_simulator_imports_without_heavy_deps():
    code = (
        "import sys, simulator\n"
        "bad = {'cv2', 'lmfit', 'matplotlib', 'pandas'} & {m.split('.')[0] for m in sys.modules}\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
