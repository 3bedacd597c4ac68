# The trustpatrol image: one image for the router, the authority and every robot (deploy/compose.yaml).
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
