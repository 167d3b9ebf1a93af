# pilco-lab in a container: exactly what the README's first command does (`make serve`),
# with the system libraries installed at build time. Built by ../docker-compose.yml.
FROM python:3.11-bookworm
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq make \
        libegl1 libgl1 libgl1-mesa-dri libosmesa6 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN make .venv/.installed
ENV OPENBLAS_NUM_THREADS=1 MUJOCO_GL=egl PILCO_HOST=0.0.0.0
EXPOSE 8000 8080
VOLUME /app/data
CMD ["make", "serve"]
