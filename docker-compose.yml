# One service: the image of server/Dockerfile runs `make serve` (the README's first command).
# Inside the container the API binds 0.0.0.0, so it requires a bearer token: set PILCO_TOKEN,
# or read the generated one from the start-up log. The ports are published on loopback only.
# (No Docker engine runs on the development machines; tests/server/test_compose.py checks
# that this file matches the service's defaults.)
services:
  pilco-lab:
    build:
      context: .
      dockerfile: server/Dockerfile
    environment:
      PILCO_HOST: 0.0.0.0
      PILCO_PORT: "8000"
      PILCO_VISER_PORT: "8080"
      PILCO_TOKEN: ${PILCO_TOKEN:-}
      OPENBLAS_NUM_THREADS: "1"
      MUJOCO_GL: egl
    command: ["make", "serve"]
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    volumes:
      - pilco-data:/app/data
    # The real arm (README, "The real arm"): add PILCO_DRIVER: lynx, PILCO_SERIAL: /dev/ttyUSB0
    # and PILCO_CAMERA: realsense (or openni) above, and pass the board and the camera in:
    # devices: ["/dev/ttyUSB0:/dev/ttyUSB0", "/dev/bus/usb:/dev/bus/usb"]

volumes:
  pilco-data:
