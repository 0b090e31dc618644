// Starts Swagger UI on /docs (server/http/docs.py) from the locally served bundle.
const root = document.getElementById("swagger-ui");
window.SwaggerUIBundle({ url: root.dataset.openapi, dom_id: "#swagger-ui", deepLinking: true });
