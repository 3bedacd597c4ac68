# The trustpatrol image: one image for the authority and every robot (the router uses eclipse/zenoh).
#   docker build -f deploy/Dockerfile -t trustpatrol .
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY trustpatrol ./trustpatrol
COPY agents ./agents
COPY authority ./authority
COPY common ./common
COPY deploy ./deploy
COPY experiments ./experiments
RUN pip install --no-cache-dir .
ENTRYPOINT ["trustpatrol"]
