// The one connection to cadmeshd: a gRPC-web transport to the daemon that served the page,
// with the bearer token (asked once, kept for the tab) and this tab's client id on every call.

import {
  createClient,
  type Client,
  type Interceptor,
  ConnectError,
  Code,
} from "@connectrpc/connect";
import { createGrpcWebTransport } from "@connectrpc/connect-web";
import { Cadmesh } from "../gen/cadmesh/v1/cadmesh_pb.js";

export type Api = Client<typeof Cadmesh>;

const TOKEN_KEY = "cadmesh.token";

/** The token for this tab, if one was given. */
export function token(): string | null {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(value: string | null): void {
  if (value) sessionStorage.setItem(TOKEN_KEY, value);
  else sessionStorage.removeItem(TOKEN_KEY);
}

/** This tab's name for the daemon's fair turns and its supersede keys. */
export const clientId = `web-${Math.random().toString(36).slice(2, 10)}`;

const identify: Interceptor = (next) => async (req) => {
  req.header.set("x-cadmesh-client", clientId);
  const t = token();
  if (t) req.header.set("authorization", `Bearer ${t}`);
  return next(req);
};

/** A client of the daemon at `baseUrl` (the page's own origin by default). */
export function connect(baseUrl = location.origin): Api {
  const transport = createGrpcWebTransport({ baseUrl, interceptors: [identify] });
  return createClient(Cadmesh, transport);
}

/** A failure in words a user can act on. */
export function describe(e: unknown): string {
  const err = ConnectError.from(e);
  switch (err.code) {
    case Code.Unauthenticated:
      return "The daemon needs a token (or this one is wrong).";
    case Code.Unavailable:
      return "Cannot reach cadmeshd. Is it running?";
    case Code.Canceled:
      return "Cancelled.";
    default:
      return err.rawMessage || err.message;
  }
}

export function isCode(e: unknown, code: Code): boolean {
  return ConnectError.from(e).code === code;
}

export { Code };
