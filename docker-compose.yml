# Mirrors the README exactly: `make serve` in a Debian Python image, the repository mounted at
# /app, data/ kept on the host. (No Docker engine runs on the development machines; this file is
# for labs that have one.)
services:
  pilco-lab:
    image: python:3.11-bookworm
    working_dir: /app
    volumes:
      - .:/app
    environment:
      OPENBLAS_NUM_THREADS: "1"
      MUJOCO_GL: egl
    command: ["make", "serve"]
    ports:
      - "127.0.0.1:8000:8000"
