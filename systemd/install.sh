#!/usr/bin/env bash
# Install the ZodiAq firmware on the robot's Raspberry Pi (Raspberry Pi OS Bookworm, Python 3.11).
# Run from a clone of the repository:  sudo systemd/install.sh
# Idempotent: re-running upgrades the code and keeps /etc/zodiaq and /var/lib/zodiaq as they are.
set -euo pipefail

SRC="$(cd "$(dirname "$0")/.." && pwd)"
PREFIX=/opt/zodiaq
CONF=/etc/zodiaq

[ "$(id -u)" -eq 0 ] || { echo "install.sh: run as root (sudo)" >&2; exit 1; }

# I2C for the sensors and motor HATs; a low bus clock because the BNO055 stretches the clock,
# which the Pi's controller handles badly (hardware.md section 2).
if command -v raspi-config >/dev/null; then
  raspi-config nonint do_i2c 0
fi
BOOTCFG=/boot/firmware/config.txt
[ -f "$BOOTCFG" ] || BOOTCFG=/boot/config.txt
if [ -f "$BOOTCFG" ] && ! grep -q '^dtparam=i2c_arm_baudrate=' "$BOOTCFG"; then
  echo 'dtparam=i2c_arm_baudrate=50000' >> "$BOOTCFG"
  echo "install.sh: set the I2C clock to 50 kHz in $BOOTCFG (reboot to apply)"
fi

id zodiaq >/dev/null 2>&1 || useradd --system --home-dir /var/lib/zodiaq --shell /usr/sbin/nologin zodiaq
# The unit's SupplementaryGroups=: systemd refuses to start it (216/GROUP) if one is missing.
# Raspberry Pi OS has all three (its udev rules give /dev/i2c-* to i2c, USB serial to dialout).
for group in i2c dialout video; do
  getent group "$group" >/dev/null || groupadd --system "$group"
  usermod -aG "$group" zodiaq
done

# The venv sees the system packages so that picamera2 (Raspberry Pi OS apt only) is importable.
apt-get install -y python3-venv python3-picamera2 >/dev/null || true
mkdir -p "$PREFIX"
rm -rf "$PREFIX/src"
cp -a "$SRC" "$PREFIX/src"
[ -x "$PREFIX/venv/bin/python" ] || python3 -m venv --system-site-packages "$PREFIX/venv"
"$PREFIX/venv/bin/pip" install --upgrade --quiet "$PREFIX/src[pi]"

install -d -m 0750 -o zodiaq -g zodiaq "$CONF" /var/lib/zodiaq /var/log/zodiaq
if [ ! -f "$CONF/zodiaq.yaml" ]; then
  install -m 0640 -o root -g zodiaq "$SRC/config/zodiaq.yaml" "$CONF/zodiaq.yaml"
  echo "install.sh: wrote $CONF/zodiaq.yaml; edit it for this robot"
fi
if [ ! -f "$CONF/link.key" ]; then
  umask 077
  head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$CONF/link.key"
  echo >> "$CONF/link.key"
  chown zodiaq:zodiaq "$CONF/link.key"
  chmod 0600 "$CONF/link.key"
  echo "install.sh: made a new link key in $CONF/link.key; copy it (securely) to the surface station"
fi

install -m 0644 "$SRC/systemd/zodiaq-fw.service" /etc/systemd/system/zodiaq-fw.service
systemctl daemon-reload
systemctl enable zodiaq-fw.service
"$PREFIX/venv/bin/zodiaq-fw" check-config "$CONF/zodiaq.yaml"
echo "install.sh: done. Start with: sudo systemctl start zodiaq-fw; follow with: journalctl -u zodiaq-fw -f"
