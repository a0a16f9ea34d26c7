#!/usr/bin/env bash
# Remakes the third-party files shipped in the repository from the Debian
# packages that carry them (run as root on Debian/Ubuntu).
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive
apt-get install -y fonts-dejavu-core
cp /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf assets/fonts/DejaVuSans.ttf
echo "assets/fonts/DejaVuSans.ttf: from fonts-dejavu-core (licence: assets/fonts/LICENSE)"
